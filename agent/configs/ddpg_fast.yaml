# DDPG "fast" preset: still DDPG (one critic, deterministic actor, no target smoothing), sized
# for the 2-core CPU machine. Changes from "thesis", each measured or cited:
#  - 64-64 networks (L2F's size, notes §1), batch 256, one gradient step every 2 env steps:
#    bench/bench_ddpg.py on the shared 2-core VM (1 thread): a 64-64/b256 update costs 0.3-0.7x
#    a thesis 400-300/b64 one (2.4-4.5 ms vs 4.9-7.5 ms; 256-256/b256 costs 7-14 ms, about 2x),
#    so learning costs 0.16-0.35x the thesis's per env step (1.2 vs 7.5 ms), while each env step
#    still feeds 128 sampled transitions to the critic (thesis: 64);
#  - lr 1e-3 / 1e-3 and tau 0.005 (SB3's DDPG defaults, notes §4): faster tracking with the larger batch;
#  - 5,000 warm-up steps of uniform random actions (fills the buffer with diverse data before learning);
#  - Gaussian noise 0.3 -> 0.05 over 300k steps (exploration decay, thesis §2.5.1.6).
agent:
  algorithm: ddpg
  critic_action_layer: second
  actor_hidden: [64, 64]
  critic_hidden: [64, 64]
  actor_lr: 1.0e-3
  critic_lr: 1.0e-3
  critic_weight_decay: 0.0
  gamma: 0.99
  n_step: 1
  tau: 0.005
  batch_size: 256
  replay_size: 1000000
  warmup_steps: 5000
  warmup: uniform
  update_every: 2
  gradient_steps: 1
  policy_delay: 1
  twin_min_weight: 1.0          # unused: one critic
  target_noise: 0.0
  target_noise_clip: 0.5
  target_noise_final: null     # null: the smoothing stays target_noise (else it decays with the exploration noise)
  noise: gaussian
  noise_sigma: 0.3
  noise_sigma_final: 0.05
  noise_decay_steps: 300000
  pink_horizon: 200            # unused with gaussian noise
  ou_theta: 0.15               # unused with gaussian noise
  ou_mu: 0.0
  ou_dt: 1.0
  noise_off_after_steps: null
  torch_threads: 1
  # learning from demonstrations (agent/learner/demos.py; Vecerik 2017, Nair 2018): off here; the trainer tunes them
  demo_fraction: 0.0           # share of each batch from demo rows (e.g. 0.25)
  pretrain_updates: 0          # pretrain() steps: BC of the actor + critic TD, then hard target copies
  pretrain_lr: 1.0e-3          # Adam rate of the BC steps in pretrain()
  bc_weight: 0.0               # lambda_BC of the Q-filtered BC term in the actor loss (0 = none)
  bc_decay_updates: 0          # actor updates over which lambda_BC decays linearly to 0 (0 = constant)
  bc_q_filter: true            # clone only where Q(s, a_demo) > Q(s, mu(s))
  bc_q_normalise: true         # with bc_weight > 0: policy term -Q/mean|Q| (TD3+BC)
  actor_delay_updates: 0       # critic-only updates after pretrain() / from the start
  fly_target_actor: false      # the actor flies (evaluations, agent-fly); true: its Polyak average
  caps_temporal: 0.0           # CAPS action smoothness (agent/learner/ddpg.py DDPG.caps_terms): off
  caps_spatial: 0.0
  caps_sigma: 0.05
  curriculum_pass_penalty: 0.0   # the pass curriculum (agent/learner/ddpg.py): off
  curriculum_steps: [0, 0]
