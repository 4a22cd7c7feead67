# "td3" preset, the default of agent-train: TD3 (Fujimoto et al. 2018) sized for a 2-core CPU.
# How it was chosen (measured, docs/learning.md): from scratch on the task's exploring starts,
# held-out success under the thesis rules vs env steps, side by side with the alternatives.
#  - TD3 over DDPG: twin critics against overestimation next to the +-10 terminal rewards;
#    target smoothing 0.2 (clip 0.5) and the actor every 2nd critic update, Fujimoto's values;
#  - 64-64 networks, batch 256, Adam 3e-4 (actor) / 1e-3 (critic), tau 0.005 (notes: L2F, SB3);
#    the action enters the critic at its input (Fujimoto's critic);
#  - 3-step returns: the success bonus and the time cost reach the critic 3x faster than with 1 step;
#  - Gaussian exploration 0.1 (x the task's moment scale 0.5 on the moments: ~3x the PD pilot's
#    median moment, where the fast preset's 0.3 was ~10x), constant;
#  - warm-up: 1,000 steps with the initial actor (outputs ~0: a hover) plus that noise, not
#    uniform actions (uniform actions tumble the vehicle within a second).
agent:
  algorithm: td3
  actor_hidden: [64, 64]
  critic_hidden: [64, 64]
  critic_action_layer: input
  actor_lr: 3.0e-4
  critic_lr: 1.0e-3
  critic_weight_decay: 0.0
  gamma: 0.99
  n_step: 3
  tau: 0.005
  batch_size: 256
  replay_size: 1000000
  warmup_steps: 1000
  warmup: policy
  update_every: 1
  gradient_steps: 1
  policy_delay: 2
  twin_min_weight: 1.0          # the target is min(Q1', Q2') (Fujimoto); < 1 mixes in their mean (WD3)
  target_noise: 0.2
  target_noise_clip: 0.5
  target_noise_final: null     # null: the smoothing stays target_noise (else it decays with the exploration noise)
  noise: gaussian
  noise_sigma: 0.1
  noise_sigma_final: 0.1
  noise_decay_steps: 0
  pink_horizon: 200            # unused with gaussian noise (noise: pink: steps per drawn sequence)
  ou_theta: 0.15               # unused with gaussian noise
  ou_mu: 0.0
  ou_dt: 1.0
  noise_off_after_steps: null
  torch_threads: 1
  demo_fraction: 0.0           # learning from demonstrations (agent/learner/demos.py): off
  pretrain_updates: 0
  pretrain_lr: 1.0e-3
  bc_weight: 0.0
  bc_decay_updates: 0
  bc_q_filter: true
  bc_q_normalise: true
  actor_delay_updates: 0
  fly_target_actor: false      # the actor flies (evaluations, agent-fly); true: the target actor, its Polyak average
  caps_temporal: 0.0           # CAPS action smoothness (agent/learner/ddpg.py DDPG.caps_terms): off
  caps_spatial: 0.0
  caps_sigma: 0.05
