# Vehicle parameters: the 3DR Iris quadcopter as modelled in PX4's Gazebo SITL.
#
# Source (checked): PX4/PX4-SITL_gazebo-classic, models/iris/iris.sdf.jinja (base_link
# <inertial> and the four libgazebo_motor_model plugins). The Iris is an "x" frame; the thesis
# model is "+" (sitl/mixer.py), so L is the mean rotor distance from the centre and the
# moment limits below are our choice, not PX4's. Every key must be present; a user file may
# override any of them (DESIGN §6). Units are in the key names.
vehicle:
  mass_kg: 1.5             # iris.sdf base_link <mass>1.5</mass> (the 15 g IMU link and 5 g rotors are left out)
  g_mps2: 9.81             # standard gravity, rounded as in most SITLs
  arm_length_m: 0.247      # mean of the rotor-joint distances in iris.sdf: rotor_0/2 at (±0.13, 0.22) m -> 0.2555 m,
                           # rotor_1/3 at (-0.13, ±0.20) m -> 0.2385 m; mean 0.2470 m
  Ixx_kgm2: 0.029125       # iris.sdf <ixx>0.029125</ixx>
  Iyy_kgm2: 0.029125       # iris.sdf <iyy>0.029125</iyy>
  Izz_kgm2: 0.055225       # iris.sdf <izz>0.055225</izz>
  k_T: 5.84e-06            # N/(rad/s)^2, iris.sdf motor plugin <motorConstant>5.84e-06</motorConstant> (thrust = k_T w^2)
  k_MT: 3.504e-07          # N*m/(rad/s)^2 = <momentConstant>0.06</momentConstant> m x k_T (rotor moment = 0.06 m x thrust)
  omega_max_rad_s: 1100.0  # iris.sdf <maxRotVelocity>1100</maxRotVelocity>
  # Total thrust range of eq 3.34.
  # T_max = 4 k_T w_max^2 = 4 x 5.84e-6 x 1100^2 = 28.2656 N: all the rotors give;
  #         thrust-to-weight T_max / (m g) = 28.2656 / 14.715 = 1.921.
  # T_min = 2 m g - T_max = 29.43 - 28.2656 = 1.1644 N (0.079 m g, rotors at 223 rad/s, 20% of w_max).
  #         Below the weight so that c_T = -1 descends (at up to 8.3 m/s^2 net); chosen so that
  #         c_T = 0 is exactly the hover thrust (T_min + T_max)/2 = m g, which makes the action
  #         space symmetric about hover and the cleared command (0, 0, 0) a hover.
  T_min_N: 1.1644
  T_max_N: 28.2656
  # Moment limits of eqs 3.35-3.36 (ours; same for roll and pitch: Ixx = Iyy and one arm length).
  # A full moment M shifts one rotor pair by +-d in w^2, d = M / (2 k_T L); 1.0 N*m gives
  # d = 1 / (2 x 5.84e-6 x 0.247) = 346,625 (rad/s)^2. Hover needs w^2 = m g / (4 k_T) = 629,923
  # (793.7 rad/s), with 580,077 of headroom to w_max^2 = 1,210,000, so full roll and pitch
  # together do not saturate for any thrust with 346,625 <= T/(4 k_T) <= 863,375, i.e.
  # 8.10 N <= T <= 20.17 N = 0.55 .. 1.37 m g (c_T in [-0.49, 0.40]). The largest moment that
  # would not saturate at hover is 2 k_T L x 580,077 = 1.67 N*m. Angular acceleration at full
  # moment: 1.0 / 0.029125 = 34.3 rad/s^2.
  Mx_max_Nm: 1.0
  My_max_Nm: 1.0
  # Speed limits per axis (thesis 3.3.1.2: they stand in for aerodynamic drag).
  # PX4 multicopter defaults, src/modules/mc_pos_control/multicopter_position_control_limits_params.c:
  # MPC_XY_VEL_MAX = 12 m/s (horizontal), MPC_Z_VEL_MAX_UP = 3 m/s, MPC_Z_VEL_MAX_DN = 1.5 m/s.
  # The thesis has one limit per axis, so the vertical one is symmetric: 3 m/s, PX4's ascent
  # limit. (It is above the default crash speed, 2 m/s, so a full-speed descent into the ground
  # is a crash.)
  v_max_x_mps: 12.0
  v_max_y_mps: 12.0
  v_max_z_mps: 3.0

# Onboard controllers (sitl/control.py: the cascade position -> velocity -> attitude -> body rates ->
# coefficients, flown by the autopilot modes). Derivations in sitl/control.py's docstring; step
# responses measured on this vehicle in tests/test_control.py (20 ms control period).
control:
  rate_k_per_s: 25.0         # P_{k+1} - P_sp = (1 - k dt)(P_k - P_sp): the error halves every 20 ms period
  rate_max_rad_s: 3.0        # body-rate setpoints at most this (full moment slews 34 rad/s^2 on the Iris)
  attitude_k_per_s: 6.0      # <= rate_k / 4: damping ~1 (no overshoot); natural frequency sqrt(25 x 6) = 12 rad/s
  tilt_max_deg: 35.0         # PX4 MPC_TILTMAX_AIR default 45; 35 leaves T_max/(m g cos 35) = 1.57 of climb margin
  velocity_k_xy_per_s: 2.0   # horizontal: 6x below the attitude loop's natural frequency
  velocity_k_z_per_s: 4.0    # vertical acts through the thrust, which is instant (ideal motors)
  position_k_xy_per_s: 1.0   # PX4 MPC_XY_P 0.95; damping 1/2 sqrt(k_v / k_p) = 0.71
  position_k_z_per_s: 1.0    # PX4 MPC_Z_P 1.0

# The autopilot modes' settings (sitl/modes.py), PARAM_SET-able under their PX4 names with PX4's
# meanings (--identity px4). PX4 defaults (src/modules/*/..._params.c) unless said otherwise.
autopilot:
  takeoff_alt_m: 2.5          # MIS_TAKEOFF_ALT
  cruise_speed_mps: 5.0       # MPC_XY_CRUISE
  climb_speed_mps: 3.0        # MPC_Z_V_AUTO_UP (= the vehicle's v_max_z_mps)
  descent_speed_mps: 1.5      # MPC_Z_V_AUTO_DN (below the crash speed, 2 m/s)
  takeoff_speed_mps: 1.5      # MPC_TKO_SPEED
  land_speed_mps: 0.7         # MPC_LAND_SPEED
  land_slow_alt_m: 5.0        # MPC_LAND_ALT2
  rtl_return_alt_m: 60.0      # RTL_RETURN_ALT
  acceptance_radius_m: 2.0    # NAV_ACC_RAD (ours; PX4's generic default, 10 m, is sized for fixed wings)
  alt_acceptance_m: 0.8       # NAV_MC_ALT_RAD
  offboard_loss_s: 1.0        # COM_OF_LOSS_T
  offboard_loss_action: hold  # COM_OBL_RC_ACT 5 (Hold); land = 4 (PX4's default, 0 = Position mode, is a mode this vehicle lacks)
  disarm_land_s: 2.0          # COM_DISARM_LAND
