# DDPG "fast" preset: still DDPG (one critic, deterministic actor, no target smoothing), sized
# for the 2-core CPU machine. Changes from "thesis", each measured or cited:
#  - 256-256 networks, batch 256, one gradient step every 2 env steps: bench/bench_ddpg.py
#    measures the cost per env step (README figures); L2F (notes §1) and CleanRL use similar sizes;
#  - lr 1e-3 / 1e-3 and tau 0.005 (SB3's DDPG defaults, notes §4): faster tracking with the larger batch;
#  - 5,000 warm-up steps of uniform random actions (fills the buffer with diverse data before learning);
#  - Gaussian noise 0.3 -> 0.05 over 300k steps (exploration decay, thesis §2.5.1.6).
agent:
  actor_hidden: [256, 256]
  critic_hidden: [256, 256]
  actor_lr: 1.0e-3
  critic_lr: 1.0e-3
  critic_weight_decay: 0.0
  gamma: 0.99
  tau: 0.005
  batch_size: 256
  replay_size: 1000000
  warmup_steps: 5000
  update_every: 2
  gradient_steps: 1
  noise: gaussian
  noise_sigma: 0.3
  noise_sigma_final: 0.05
  noise_decay_steps: 300000
  ou_theta: 0.15               # unused with gaussian noise
  ou_mu: 0.0
  ou_dt: 1.0
  noise_off_after_steps: null
  torch_threads: 1
