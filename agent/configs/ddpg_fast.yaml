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
  actor_hidden: [64, 64]
  critic_hidden: [64, 64]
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
