# Case 1 of the paper (§6.1): rectangular reference, AVPSMO-MPC vs plain MPC.
# Units: SI, radians; poses in the odom frame, disturbances in base_link (REP-103).
# "paper" = value printed in the paper; "ours" = our choice where it is silent.
name: rectangle
description: Paper case 1 - rectangle driven by piecewise-constant wheel speeds, sinusoidal disturbance
sample_time_s: 0.1          # T [s] (paper §6)
duration_s: 160.0           # T_c [s] (paper §6)

# robot, mpc and limits: the defaults (paper §6 geometry and eq. 51 bounds; our m, J_z, J_w, D_theta
# and wheel limits), listed with units and origin by `mwmr params mpc_node`. A scenario states only
# what differs from them.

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

observers:                  # only what differs from the defaults (case 2's values; `mwmr params observer_node`)
  avpsmo:                   # paper §6.1 (case 1 values)
    varsigma: [0.1, 0.1, 0.1]
    eta1: 1.3
    eta2: 0.3
    eta3: 1.6
