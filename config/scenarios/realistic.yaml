# Case 2 of the paper (S-shape, 30-run Monte Carlo) on a base that is not the controller's model.
# Reference, start poses, Monte Carlo steps and disturbance: exactly s_shape.yaml's (a test keeps them equal).
# Plant: moderate values of what a real Mecanum base does; each option is described, with its unit and range, by
# `mwmr params plant_node`. Units: SI, radians; poses in odom, disturbances in base_link (REP-103).
name: realistic
description: Case 2 with pose noise, delayed 50 Hz odometry, geometry mismatch, lagging acceleration-limited drives
  and wheel-slip pulses
sample_time_s: 0.1          # T [s] (paper §6)
duration_s: 160.0           # T_c [s] (paper §6)

reference:                  # as s_shape.yaml (paper §6.2, eq. 54)
  type: wheel_speed_segments
  start_pose: [5.0, 3.0, 0.0]
  segments:
    - {until_s: 80.0, wheel_speeds_rad_s: [1.2, 1.3, 1.0, 1.5]}
    - {until_s: 160.0, wheel_speeds_rad_s: [1.5, 1.0, 1.0, 1.2]}

initial_pose: [4.0, 2.0, 0.0]    # run n_e starts at initial_pose + n_e * step (paper §6.2)

monte_carlo:
  runs: 30                          # n_e = 1..30 (paper)
  initial_pose_step_per_run: [-0.01, -0.01, 0.0]
  disturbance_scale_per_run: 0.01   # f = 0.01 n_e (f_x, f_y, f_w) (paper)

disturbance:                # unscaled (f_x, f_y, f_w) in base_link (paper §6.2)
  x:
    offset: 0.5
    terms:
      - {amplitude: 0.5, frequency_rad_s: 0.5, function: sin}
  y:
    terms:
      - {amplitude: 1.0, frequency_rad_s: 0.07, function: sin}
      - {amplitude: 0.5, frequency_rad_s: 0.05, function: cos}
  w:
    terms:
      - {amplitude: 1.0, frequency_rad_s: 0.1, function: sin}
      - {amplitude: 0.5, frequency_rad_s: 0.5, function: cos}

plant:                      # ours: a small base with external localisation (e.g. a laser localiser)
  # odometry_source: measured_pose (the default; wheel_odometry: dead reckoning from the encoders)
  odom_position_noise_std_m: 0.01       # 1 cm on x and y [m]
  odom_yaw_noise_std_rad: 0.01          # 10 mrad [rad]
  odom_linear_velocity_noise_std_m_s: 0.02    # [m/s]
  odom_angular_velocity_noise_std_rad_s: 0.02 # [rad/s]
  odom_rate_hz: 50.0                    # odometry and joint_states at 50 Hz, control at 10 Hz [Hz]
  odom_delay_s: 0.05                    # 50 ms transport delay [s]
  odom_delay_jitter_s: 0.01             # + uniform 0..10 ms [s]
  encoder_ticks_per_rev: 4096           # 1024-line quadrature encoders on the wheels [ticks/rev]
  wheel_radius_scale: 0.97              # rollers compressed: true r = 0.97 r_nominal
  half_length_scale: 1.05               # true L = 1.05 L_nominal
  half_width_scale: 1.05                # true l = 1.05 l_nominal
  wheel_lag_time_constant_s: 0.05       # drives' velocity loops: 50 ms [s]
  drive_acceleration_limit_rad_s2: 10.0 # half the controller's 20 rad/s^2 limit [rad/s^2]
  drive_deadband_rad_s: 0.05            # the drives do not start below 0.05 rad/s [rad/s]
  slip_rate_hz: 0.05                    # one slip pulse every 20 s on average [1/s]
  slip_duration_s: 0.3                  # [s]
  slip_magnitude: [0.1, 0.1, 0.2]       # +- per axis [m/s, m/s, rad/s]
  seed: 1                               # run n_e uses seed + n_e - 1

# Observers: the paper's laws with one noise option, the same for all five (fair), chosen by measurement
# (README, "A realistic base"): a 0.3 s first-order low-pass of the published estimate. Over case 2's runs
# 5, 10, ..., 30 it cut AVPSMO's estimation IAE from 31.5 to 12.6, its median steady error from 75 to 55 mm
# and its wheel-command chattering from 46 to 28 rad/s^2; 0.5 s and 1 s filter more and track worse. Set it
# to 0 for the paper's observers.
observers:
  avpsmo: {estimate_filter_time_constant_s: 0.3}   # [s]
  dpsmo: {estimate_filter_time_constant_s: 0.3}
  smdo: {estimate_filter_time_constant_s: 0.3}
  atsmdo: {estimate_filter_time_constant_s: 0.3}
  neso: {estimate_filter_time_constant_s: 0.3}
