# Case 2 of the paper (§6.2): S-shaped reference, 30 runs x 6 controllers.
# Units: SI, radians; poses in the odom frame, disturbances in base_link (REP-103).
# "paper" = value printed in the paper; "ours" = our choice where it is silent.
name: s_shape
description: Paper case 2 - S-shape, run n_e starts at (4 - 0.01 n_e, 2 - 0.01 n_e, 0) with disturbance 0.01 n_e f
sample_time_s: 0.1          # T [s] (paper §6)
duration_s: 160.0           # T_c [s] (paper §6)

# robot, mpc and limits: the defaults (paper §6 geometry and eq. 51 bounds; our m, J_z, J_w, D_theta
# and wheel limits), listed with units and origin by `mwmr params mpc_node`. A scenario states only
# what differs from them.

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

# observers: the defaults are the paper's §6.2 values of case 2 (`mwmr params observer_node`).
