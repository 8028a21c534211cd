# Case 2 of the paper (§6.2): S-shaped reference, 30 runs x 6 controllers.
# Units: SI, radians; poses in the odom frame, disturbances in base_link (REP-103).
# "paper" = value printed in the paper; "ours" = our choice where it is silent.
name: s_shape
description: Paper case 2 - S-shape, run n_e starts at (4 - 0.01 n_e, 2 - 0.01 n_e, 0) with disturbance 0.01 n_e f
sample_time_s: 0.1          # T [s] (paper §6)
duration_s: 160.0           # T_c [s] (paper §6)

robot:
  wheel_radius_m: 0.05      # r (paper §6)
  half_length_m: 0.35       # L (paper §6)
  half_width_m: 0.25        # l (paper §6)
  mass_kg: 20.0             # m (ours: small 0.7 m x 0.5 m base)
  yaw_inertia_kg_m2: 1.23   # J_z (ours: uniform plate, m (a^2 + b^2) / 12)
  wheel_inertia_kg_m2: 6.25e-4   # J_w (ours: 0.5 kg disc, r = 0.05 m)
  viscous_friction_n_m_s: 0.01   # D_theta [N m s/rad] (ours)
  static_friction_n_m: 0.0       # f [N m] (ours: eq. 12 with f = 0)

reference:                  # virtual robot R_r (paper §6.2, eq. 54)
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

mpc:                        # paper §6.1 and eq. (51)
  prediction_horizon: 5
  control_horizon: 2
  state_weights: [100.0, 100.0, 100.0, 50.0, 50.0, 50.0]
  input_rate_weights: [1.0, 1.0, 1.0, 1.0]
  torque_min_n_m: [-6.0, -6.0, -6.0, -6.0]
  torque_max_n_m: [6.0, 6.0, 6.0, 6.0]
  torque_rate_min_n_m: [-0.5, -0.5, -0.5, -0.5]
  torque_rate_max_n_m: [0.5, 0.5, 0.5, 0.5]

limits:                     # final wheel command limits (ours)
  max_wheel_speed_rad_s: 20.0
  max_wheel_acceleration_rad_s2: 20.0

observers:
  avpsmo:                   # paper §6.2 (case 2 values)
    xi: [0.2, 0.2, 0.2]          # printed as eps1 = eps2 = eps3
    varsigma: [0.2, 0.2, 0.2]
    kappa: [0.2, 0.2, 0.2]
    sigma: [0.1, 0.1, 0.1]
    eta1: 1.5
    eta2: 0.1
    eta3: 1.5
    boundary_layer: 1.0          # chi (not given for case 2: case 1's value)
    delta: 50.0                  # "sigma -> infinity" in tanh(|s|^delta) (ours: 50)
    k1_initial: [3.0, 3.0, 3.0]  # K_i(0) not given (ours: DPSMO's gains)
    k2_initial: [1.0, 1.0, 1.0]
    k3_initial: [3.0, 3.0, 3.0]
    k4_initial: [1.0, 1.0, 1.0]
  # §6.2 parameters of the compared observers
  dpsmo: {k1: [3, 3, 3], k2: [1, 1, 1], k3: [3, 3, 3], k4: [1, 1, 1], epsilon1: 1.5, epsilon2: 0.5}
  smdo: {k1: [3, 3, 3], k2: [1, 1, 1]}
  atsmdo: {k1: [1, 1, 1], k2: [0.1, 0.1, 0.1], k3: [3, 3, 3], k4: [0.05, 0.05, 0.05], m: 2, n: 1, rho: 0.07}
  neso: {epsilon: 0.1, g_function: linear}

plant:                      # beyond the paper, all off (ours)
  rk4_substeps: 2 
  wheel_radius_scale: 1.0
  half_length_scale: 1.0
  half_width_scale: 1.0
  odom_position_noise_std_m: 0.0
  odom_yaw_noise_std_rad: 0.0
  wheel_lag_time_constant_s: 0.0
  seed: 0
