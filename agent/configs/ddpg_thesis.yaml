# "thesis" preset: the thesis setting, reproducible. The learner is Lillicrap et al.'s (2016) DDPG
# exactly as the thesis lists it (§2.5.2.2); the task below trains as the thesis did: every
# episode starts on the r = 10 m sphere at rest (eq 3.1), the §3.1 rules (divergence at 90°
# after 50 steps, 30 s) and reward model 1 in training too, the 12 thesis features scaled to
# [0, 1] (§3.3.4), full moment authority, a decision every control period.
# Every key of `agent:` must be present; a user file's `agent:`/`task:` sections override them.
task:
  obs_normalization: scale01
  obs_attitude: euler
  obs_prev_action: false
  obs_near_field_m: 0.0
  obs_line_of_sight: false
  obs_pos_bound_m: 15.0
  obs_vel_bound_mps: 12.0
  obs_rate_bound_rad_s: 10.0
  action_moment_scale: 1.0
  action_repeat: 1
  train:
    start: task
    rules: {}
agent:
  algorithm: ddpg
  critic_action_layer: second  # the action enters at the second hidden layer
  actor_hidden: [400, 300]     # two ReLU hidden layers, tanh output
  critic_hidden: [400, 300]    # the action enters at the second hidden layer
  actor_lr: 1.0e-4             # alpha, Adam
  critic_lr: 1.0e-3            # beta, Adam
  critic_weight_decay: 0.0     # Lillicrap had L2 1e-2 on the critic; the thesis lists none (and used no batch norm)
  gamma: 0.99
  n_step: 1                    # one-step targets (eq 2.31)
  tau: 0.001                   # eq 2.34
  batch_size: 64
  replay_size: 1000000
  warmup_steps: 0              # Algorithm 1 acts with the policy from the first step (updates start at batch_size transitions)
  warmup: uniform              # unused: no warm-up
  update_every: 1              # one update per env step (Algorithm 1)
  gradient_steps: 1
  policy_delay: 1              # the actor every update (Algorithm 1)
  twin_min_weight: 1.0         # unused: one critic
  target_noise: 0.0            # no target smoothing
  target_noise_clip: 0.5
  target_noise_final: null     # null: the smoothing stays target_noise (else it decays with the exploration noise)
  noise: ou                    # eq 2.37, theta 0.15, sigma 0.2, mu 0
  noise_sigma: 0.2
  noise_sigma_final: 0.2       # no decay
  noise_decay_steps: 0
  pink_horizon: 200            # unused: OU noise
  ou_theta: 0.15
  ou_mu: 0.0
  ou_dt: 1.0                   # per control step (Lillicrap): stationary std 0.38, lag-1 correlation 0.85
  noise_off_after_steps: null  # the thesis switched noise off by hand at episode 32,400: set_exploration(False)
  torch_threads: 1             # bench/bench_ddpg.py on the shared 2-core VM: 2 threads made updates 9-26x slower
  # learning from demonstrations (agent/learner/demos.py; Vecerik 2017, Nair 2018): off: Lillicrap learns from its own experience only
  demo_fraction: 0.0           # share of each batch from demo rows (e.g. 0.25)
  pretrain_updates: 0          # pretrain() steps: BC of the actor + critic TD, then hard target copies
  pretrain_lr: 1.0e-3          # Adam rate of the BC steps in pretrain()
  bc_weight: 0.0               # lambda_BC of the Q-filtered BC term in the actor loss (0 = none)
  bc_decay_updates: 0          # actor updates over which lambda_BC decays linearly to 0 (0 = constant)
  bc_q_filter: true            # clone only where Q(s, a_demo) > Q(s, mu(s))
  bc_q_normalise: true         # with bc_weight > 0: policy term -Q/mean|Q| (TD3+BC)
  actor_delay_updates: 0       # critic-only updates after pretrain() / from the start
  fly_target_actor: false      # the actor flies (Algorithm 1)
  caps_temporal: 0.0           # CAPS action smoothness (agent/learner/ddpg.py DDPG.caps_terms): off
  caps_spatial: 0.0
  caps_sigma: 0.05
  curriculum_pass_penalty: 0.0   # the pass curriculum (agent/learner/ddpg.py): off
  curriculum_steps: [0, 0]
