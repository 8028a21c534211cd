# Case 1 of the paper (§6.1): rectangular reference, AVPSMO-MPC vs plain MPC.
# Units: SI, radians; poses in the odom frame, disturbances in base_link (REP-103).
# "paper" = value printed in the paper; "ours" = our choice where it is silent.
name: rectangle
description: Paper case 1 - rectangle driven by piecewise-constant wheel speeds, sinusoidal disturbance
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

reference:                  # virtual robot R_r (paper §6.1)
  type: wheel_speed_segments
  start_pose: [5.0, 3.0, 0.0]    # (x_r, y_r, phi_r) [m, m, rad] (paper)
  segments:
    - {until_s: 40.0, wheel_speeds_rad_s: [2.0, 2.0, 2.0, 2.0]}       # +x (paper)
    - {until_s: 80.0, wheel_speeds_rad_s: [2.0, -2.0, -2.0, 2.0]}     # -y (paper)
    - {until_s: 120.0, wheel_speeds_rad_s: [-2.0, -2.0, -2.0, -2.0]}  # -x (paper)
    - {until_s: 160.0, wheel_speeds_rad_s: [-2.0, 2.0, 2.0, -2.0]}    # +y (garbled in the paper; closes the rectangle)

initial_pose: [4.0, 3.2, 0.0]    # (x, y, phi) of R [m, m, rad] (paper)

disturbance:                # f in base_link [m/s, m/s, rad/s] (paper §6.1)
  x:
    terms:
      - {amplitude: 0.08, frequency_rad_s: 0.2, function: sin}
      - {amplitude: 0.04, frequency_rad_s: 0.1, function: cos}
  y:
    terms:
      - {amplitude: 0.08, frequency_rad_s: 0.1, function: cos}
  w:
    terms:
      - {amplitude: 0.04, frequency_rad_s: 0.2, function: sin}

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
  avpsmo:                   # paper §6.1 (case 1 values)
    xi: [0.2, 0.2, 0.2]          # printed as eps1 = eps2 = eps3
    varsigma: [0.1, 0.1, 0.1]
    kappa: [0.2, 0.2, 0.2]
    sigma: [0.1, 0.1, 0.1]
    eta1: 1.3
    eta2: 0.3
    eta3: 1.6
    boundary_layer: 1.0          # chi
    delta: 50.0                  # "sigma -> infinity" in tanh(|s|^delta) (ours: 50)
    k1_initial: [3.0, 3.0, 3.0]  # K_i(0) not given (ours: DPSMO's gains)
    k2_initial: [1.0, 1.0, 1.0]
    k3_initial: [3.0, 3.0, 3.0]
    k4_initial: [1.0, 1.0, 1.0]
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
