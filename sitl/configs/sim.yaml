# Sim settings (section `sim`, dataclass sitl.settings.SimSettings). Every key is set here; a
# user file (`sitl-run --config FILE`) may override any subset. Units are in the key names.
sim:
  physics:                      # sitl.vehicle.PhysicsSettings
    integrator: rk4             # rk4, or bdf5 (thesis eq 3.33)
    bdf5_startup: rk4           # first BDF5 steps: rk4, or bdf (BDF1..BDF4)
    control_period_ms: 20       # one command = one lockstep step (DESIGN §5)
    physics_substeps: 1         # physics steps per control period (1 = one 20 ms RK4 step, the thesis's one
                                # integration per time step; error at 2 s 3.8e-7 m, bench/bench_physics.py)
    crash_speed_mps: 2.0        # ground contact faster than this is a crash

  lockstep: false               # true: sim time advances only on control messages (also --lockstep)
  speedup: 1.0                  # real-time mode: sim time = wall clock x speedup (also --speedup)
  coefficient_mode: true        # SET_ATTITUDE_TARGET type_mask 132 carries coefficients, not rates
                                # (false: only SET_ACTUATOR_CONTROL_TARGET group 0 is accepted)

  # Real-time mode: no valid command for this long (sim time) while armed -> failsafe.
  failsafe_timeout_s: 1.0       # as PX4's offboard-loss COM_OF_LOSS_T default
  failsafe_action: hover        # hover (level, hold altitude: sitl/failsafe.py) or t_min (motors to T_min)

  target_ned_m: [0.0, 0.0, -10.0]   # initial target (N, E, D); a reset may move it
  target_radius_m: 0.5          # a flight "reached" the target if it came this close (DESIGN §5 terminal distance)
  reset_range_m: 1000.0         # reset start/target: |N|, |E| and height above home at most this
  reset_rate_max_rad_s: 4.0     # reset in motion (MAV_CMD_USER_2): |P|, |Q| at most this (rad/s)

  # Geodetic origin of the NED frame (home, on the ground): GLOBAL_POSITION_INT and HOME_POSITION.
  # PX4 SITL's default home (Zurich, Irchel park), familiar to QGroundControl users.
  origin_lat_deg: 47.397742
  origin_lon_deg: 8.545594
  origin_alt_m: 488.0           # AMSL

  stream_rate_hz: 20.0          # ATTITUDE, ATTITUDE_QUATERNION, LOCAL/GLOBAL position, target, actuators
  status_rate_hz: 1.0           # SYS_STATUS, HOME_POSITION, EXTENDED_SYS_STATE, SYSTEM_TIME
  peer_timeout_s: 10.0          # a peer silent this long is dropped (DESIGN §3)
  max_peers: 32                 # further senders are ignored (and counted) while this many are served
  batch_datagrams: true         # several frames per UDP datagram (lockstep replies, stream ticks)

  # Recording (sitl-run without --no-record): a new file every log_rotate_mb MB or log_rotate_minutes
  # minutes of wall clock, whichever comes first (null: never), each finished and indexed on its own.
  log_rotate_mb: 256.0          # ~2 min of full-speed lockstep, ~1 day of real-time flight
  log_rotate_minutes: 60.0
  log_writer: lean              # lean: our MCAP packer (hot path); mcap: the mcap package's Writer
  # Lockstep: the recording's display topics (/tf, /vehicle/pose, /vehicle/path, /vehicle/gps,
  # /scene) at most this often per second of wall clock, on top of their sim-time rates (null: the
  # sim-time rates alone, every 20 ms step for /tf, as in real time). /vehicle/state and /mavlink/*
  # stay complete: every step, every datagram (docs/recording.md).
  log_viz_wall_hz: 50.0
