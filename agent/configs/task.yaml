# The thesis task (DESIGN §5, thesis §3.1-3.3.4): start on a sphere around the target, fly to it.
# Every key must be present; a user file's `task:` section may override any of them.
task:
  # --- scenario (DESIGN §5 defaults) ---
  radius_m: 10.0                 # r of eq 3.1: the start lies on a sphere of this radius around the target
  terminal_distance_m: 0.5       # success when the distance to the target is at most this (§3.1 rule 1)
  time_limit_s: 30.0             # episode time limit (§3.1 rule 2): truncation, not a terminal state of the MDP
  target_ned: [0.0, 0.0, -30.0]  # m, NED; z < 0 is up: 30 m above home, 20 m above the sphere's lowest point
  start_sampling: thesis         # 'thesis' (eq 3.1, phi~U(0,pi): clusters at the poles) | 'uniform' (uniform on the sphere)
  divergence_after_steps: 50     # §3.1 rule 3 applies from this step on ...
  divergence_angle_deg: 90.0     # ... when the advance angle exceeds this (diverged: terminated, failure)

  # --- reward (agent/rewards.py; thesis §3.3.3 models 1-3, and 'progress') ---
  reward_model: model1           # model1 | model2 | model3 | progress
  # models 1-3: per-step advance-angle reward (Figures 6a, 6b, 7), terminal rewards of Algorithms 2-4
  model1_step_edges_deg: [90.0]        # step function: value i applies for edge[i-1] <= angle < edge[i]
  model1_step_values: [1.0, -1.0]      # one more value than edges: +1 toward the target, -1 away
  success_reward_constant: 500.0       # models 1/2: reward = C / (n_steps dt) [C in reward*s]; model 3: reward = C
  failure_reward_constant: 10.0        # failure (timeout, diverged, crash): reward = -C * final distance [C per m]
  # 'progress' (ours): gain (d_prev - d)/r - time_penalty dt - smoothness |a - a_prev|^2, terminal bonus/penalty
  progress_gain: 10.0                  # reward for closing the whole radius r
  time_penalty_per_s: 1.0              # per second of flight (times dt per step): makes faster better
  success_bonus: 10.0                  # once, on success
  failure_penalty: 10.0                # once, on crash or divergence (a timeout is a truncation: no penalty)
  smoothness_gain: 0.0                 # weight of |a_t - a_(t-1)|^2 per step (0 = off)

  # --- observation (agent/observation.py; thesis §3.3.4 feature scaling) ---
  obs_normalization: scale11     # scale01 (thesis: (v-lo)/(hi-lo) in [0,1]) | scale11 (same, mapped to [-1,1]) | running
  obs_attitude: sincos           # sincos (sin, cos of roll, pitch, yaw) | euler (roll, pitch, yaw, as the thesis state)
  obs_prev_action: false         # append the previous action (3 values in [-1,1])
  obs_pos_bound_m: 15.0          # reference bounds +-: position relative to the target, m (1.5 r)
  obs_vel_bound_mps: 12.0        # NED velocity, m/s (the Iris's horizontal speed limit)
  obs_rate_bound_rad_s: 10.0     # body rates P, Q, R, rad/s
  obs_running_clip: 10.0         # running standardization: clip to +- this many standard deviations
