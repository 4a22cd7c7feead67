# The task (DESIGN §5, thesis §3.1-3.3.4): start on a sphere around the target, fly to it.
# Every key must be present; a user file's `task:` section (or a preset's, agent/configs/ddpg_*.yaml)
# may override any of them. Evaluation (agent-fly, agent-train's held-out evaluations, Table 1)
# always uses the scenario and rules below; training episodes follow the `train:` part.
task:
  # --- scenario (DESIGN §5 defaults): the thesis evaluation ---
  radius_m: 10.0                 # r of eq 3.1: the start lies on a sphere of this radius around the target
  terminal_distance_m: 0.5       # success when the distance to the target is at most this (§3.1 rule 1)
  time_limit_s: 30.0             # episode time limit (§3.1 rule 2): truncation, not a terminal state of the MDP
  target_ned: [0.0, 0.0, -30.0]  # m, NED; z < 0 is up: 30 m above home, 20 m above the sphere's lowest point
  start_sampling: thesis         # 'thesis' (eq 3.1, phi~U(0,pi): clusters at the poles) | 'uniform' (uniform on the sphere)
  divergence: true               # §3.1 rule 3 on: ...
  divergence_after_steps: 50     # ... from this control step on ...
  divergence_angle_deg: 90.0     # ... an advance angle above this ends the episode (diverged: terminated, failure)
  tilt_limit_deg: 0.0            # ours, for training: a tilt above this is a failure ("tilted"); 0 = off
  max_distance_m: 0.0            # ours, for training: farther than this from the target is a failure ("lost"); 0 = off

  # --- reward (agent/mdp/rewards.py; thesis §3.3.3 models 1-3, and our 'progress' and 'min_time') ---
  reward_model: model1           # model1 | model2 | model3 | progress | min_time  (the evaluation's reported return)
  # models 1-3: per-step advance-angle reward (Figures 6a, 6b, 7), terminal rewards of Algorithms 2-4
  model1_step_edges_deg: [90.0]        # step function: value i applies for edge[i-1] <= angle < edge[i]
  model1_step_values: [1.0, -1.0]      # one more value than edges: +1 toward the target, -1 away
  success_reward_constant: 500.0       # models 1/2: reward = C / (n_steps dt) [C in reward*s]; model 3: reward = C
  failure_reward_constant: 10.0        # failure (timeout, diverged, crash): reward = -C * final distance [C per m]
  # 'progress': gain (d_prev - d)/r - time_penalty dt - smoothness |a - a_prev|^2, terminal bonus/penalty
  # 'min_time': progress_per_m (d_prev - d) - time_penalty dt - rate_cost (P^2 + Q^2) dt, terminal bonus/penalty
  progress_gain: 10.0                  # progress: reward for closing the whole radius r
  progress_per_m: 1.0                  # min_time: reward per metre closed (potential-based, Phi = -k d)
  time_penalty_per_s: 1.0              # progress, min_time: per second of flight (times dt per step): faster is better
  success_bonus: 10.0                  # progress, min_time: once, on success
  failure_penalty: 10.0                # progress, min_time: once, on crash, divergence, tilted or lost (a timeout is a truncation)
  smoothness_gain: 0.0                 # progress: weight of |a_t - a_(t-1)|^2 per step (0 = off)
  rate_cost: 0.0                       # min_time: weight of (P^2 + Q^2) dt, rad^2/s (0 = off)
  success_speed_bonus: 0.0             # min_time: on success, plus this x the closing speed (m/s) of that step (0 = off)
  time_to_go_gain: 0.0                 # min_time: plus this x (t_go before - t_go after) per step, a potential in seconds (0 = off)
  time_to_go_accel_mps2: 15.0          # min_time: the acceleration a of t_go = (sqrt(v_c^2 + 2 a d) - v_c) / a, m/s^2
  pass_penalty: 0.0                    # min_time: minus this once per pass, a step that turns closing into opening ... (0 = off)
  pass_radius_m: 3.0                   # ... nearer than this to the target, m: the miss the evaluation's divergence rule ends

  # --- observation (agent/mdp/observation.py; thesis §3.3.4 feature scaling) and action ---
  obs_normalization: scale11     # scale01 (thesis: (v-lo)/(hi-lo) in [0,1]) | scale11 (same, mapped to [-1,1]) | running
  obs_attitude: rotation         # rotation (body->NED matrix, 9) | sincos (of roll, pitch, yaw) | euler (the thesis state)
  obs_prev_action: true          # append the previous action (3 values in [-1,1])
  obs_near_field_m: 1.0          # append tanh(relative position / this): a near-field copy (0 = off)
  obs_line_of_sight: false       # append distance, closing speed and crossing speed (agent/mdp/observation.py)
  obs_pos_bound_m: 10.0          # reference bounds +-: position relative to the target, m (r)
  obs_vel_bound_mps: 4.0         # NED velocity, m/s (above the 3 m/s vertical limit; horizontal may exceed it)
  obs_rate_bound_rad_s: 4.0      # body rates P, Q, R, rad/s
  obs_running_clip: 10.0         # running standardization: clip to +- this many standard deviations
  action_moment_scale: 0.5       # c_My, c_Mx = this x the policy's moment outputs (1 = the thesis's full authority)
  action_repeat: 2               # the pilot decides every this many control periods (1 = every 20 ms, the thesis)

  # --- training (agent.mdp.task.TrainConfig): how training episodes start, end and are rewarded ---
  train:
    start: exploring             # task (every episode as the evaluation starts) | exploring (below)
    start_distance_m: [0.7, 12.0]  # exploring: distance to the target, uniform; direction uniform on the sphere
    eval_start_fraction: 0.25    # exploring: share of episodes started as the evaluation does (sphere, at rest, level)
    # the other starts are in motion (reset in motion, DESIGN §3):
    tilt_max_rad: 0.3            # roll, pitch ~ U(+-this)
    rate_max_rad_s: 1.0          # roll rate P, pitch rate Q ~ U(+-this)
    velocity_fraction: 0.7       # share of them with a velocity (the rest start with zero velocity)
    velocity_std_mps: 3.0        # NED velocity per axis ~ N(0, this^2), ...
    velocity_toward_mps: 0.0     # ... plus U(0, this) toward the target, inside the speed limits
    rules:                       # task keys training sets its own way (agent.mdp.task.TRAIN_RULE_KEYS)
      time_limit_s: 8.0          # a shorter limit (a truncation: bootstrapped, no penalty)
      divergence: false          # no "one pass or die": the critic must see the last metre
      tilt_limit_deg: 90.0       # upside down is a failure (unrecoverable at these moment scales)
      max_distance_m: 25.0
      terminal_distance_m: 0.35  # aim inside the evaluation's 0.5 m sphere
      reward_model: min_time
      progress_per_m: 1.0
      time_penalty_per_s: 2.0
      success_bonus: 5.0
      failure_penalty: 10.0
