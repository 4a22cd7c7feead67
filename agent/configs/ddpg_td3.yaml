# "td3" preset, the default of agent-train: TD3 (Fujimoto et al. 2018) sized for a 2-core CPU and
# many vehicles (sitl-run --vehicles N, agent/vehicles/vector_env.py).
# How it was chosen (measured, docs/learning.md): from scratch on the task's exploring starts,
# held-out success under the thesis rules against WALL CLOCK, side by side with the alternatives.
#  - TD3 over DDPG: twin critics against overestimation next to the +-10 terminal rewards;
#    the actor every 2nd critic update (Fujimoto);
#  - the update-to-data ratio: one critic update every 4 env steps on batches of 256 (one actor
#    update every 8 steps; every vehicle's steps counted). Search 2b (docs/learning.md: 5 seeds x
#    1,000 held-out starts, 300k steps, 4 vehicles a seed, the same seeds as Search 1) against 1 per
#    10 on 512 (about the same arithmetic per env step, in 2.5x fewer, larger updates): median
#    success 98 % (worst seed 97 %) against 97 % (79 %), T/T_min 1.50 against 1.62, 95 % of 100
#    held-out starts at a median 150k steps against 250k. Search 1 had taken 1 per 20 on 512 (the
#    default before) to 1 per 10: median 67 % -> 97 %. An update's cost is its arithmetic (~5 ms
#    at batch 512, ~2.7 ms at 256 here: floating-point bound, docs/benchmarks.md), so the schedule
#    is a choice of how to spend it; by wall clock on 16 vehicles of one sitl-run the earlier
#    ratios ran ~1,500 (1 per 20) and ~800 (1 per 10) env steps/s, and a new seed's best.pt flew 74
#    and 97 of 100 new starts after 300k steps (235 s, 377 s);
#  - the pass curriculum (Learning to Fly's penalty curriculum on the miss the evaluation counts): a
#    pass that misses the target within 3 m costs nothing until 100k env steps, then a price rising
#    to 1 at 200k, charged to every replay row. Search 3d (5 seeds x 1,000 held-out starts, 300k
#    steps) against Search 2f, the same settings without it: median success 99.5 % (worst seed
#    98.9 %) against 99.2 % (97.4 %), T/T_min 1.44 against 1.43; a price of 3 (Search 3b) was surer
#    on the median (99.7 %) and slower (1.48);
#  - the shipped policy's stabilisers (agent/policies/default-train.yaml): CAPS smoothness 0.3/0.3,
#    WD3's target 1/2 min + 1/2 mean, gentler target smoothing (0.1, clip 0.3), the target actor
#    flies, and the time-to-go potential in training's reward (task: below): without them the
#    held-out success rose to 75-80 % and fell back to 0-20 % within 20k steps;
#  - 64-64 networks, Adam 3e-4 (actor) / 1e-3 (critic), tau 0.005 (notes: L2F, SB3); the action
#    enters the critic at its input (Fujimoto's critic);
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
  update_every: 2                # one critic update per 2 env steps (all vehicles' steps counted): docs/learning.md, Search 2f
  gradient_steps: 1
  policy_delay: 2
  twin_min_weight: 0.5          # WD3 (He & Hou 2020): 1/2 min(Q1', Q2') + 1/2 their mean (1 = Fujimoto's min)
  target_noise: 0.1             # gentler target-policy smoothing than Fujimoto's 0.2 (clip 0.5)
  target_noise_clip: 0.3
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
  fly_target_actor: true       # evaluations and agent-fly fly the target actor, the actor's Polyak average
  caps_temporal: 0.3           # CAPS action smoothness (Mysore et al. 2021; agent/learner/ddpg.py DDPG.caps_terms)
  caps_spatial: 0.3
  caps_sigma: 0.05
  curriculum_pass_penalty: 1.0  # the pass curriculum (agent/learner/ddpg.py): a miss within 3 m costs 0 until
  curriculum_steps: [100000, 200000]   # 100k env steps, then up to 1 at 200k, every replay row recomputed (Search 3d)
task:
  train:
    rules:
      time_to_go_gain: 2.0      # min_time's time-to-go potential, at the time cost's own scale: braking costs at once
      terminal_distance_m: 0.25  # aim at half the evaluation's 0.5 m sphere (task.yaml's 0.35 m left passes 0.5-1.1 m off)
