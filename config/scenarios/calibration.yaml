# Calibration run for `mwmr identify` (issue 11): every parameter observable within 60 s.
# Straight runs in x and y at two speeds (wheel radius r), turns in place both ways (r / (L + l)),
# diagonals and an arc (the combined motion), each followed by a stop: the starts and stops are the
# steps the wheel drives' lag, dead time and acceleration limit show in (commanded vs joint_states).
# No external disturbance, as on a clear, level floor. Units: SI, radians; twists in base_link.
# On a real base: clear a 3 m x 3 m area around the start, then e.g.
#   reference_node --ros-args -p scenario:=calibration     (with mpc_node, observer off or plain MPC)
#   mwmr record --all --out calib.mcap                     (needs /odom, /wheel_commands, /joint_states)
#   mwmr identify calib.mcap
name: calibration
description: Calibration - straight x and y runs, turns in place, diagonals and an arc, with stops; no disturbance
sample_time_s: 0.1          # T [s] (as the paper's cases)
duration_s: 60.0            # [s]: the whole reference is 58 s, then it stands still

reference:                  # body twists (v_x [m/s], v_y [m/s], omega [rad/s]); a segment holds until until_s
  type: body_velocity_segments
  start_pose: [0.0, 0.0, 0.0]
  segments:
    - {until_s: 2.0, twist_body: [0.0, 0.0, 0.0]}      # rest: the drives' initial state
    - {until_s: 6.0, twist_body: [0.3, 0.0, 0.0]}      # +x, 6 rad/s at every wheel (r)
    - {until_s: 8.0, twist_body: [0.0, 0.0, 0.0]}
    - {until_s: 12.0, twist_body: [-0.15, 0.0, 0.0]}   # -x at half speed (a second step size: lag vs limit)
    - {until_s: 14.0, twist_body: [0.0, 0.0, 0.0]}
    - {until_s: 18.0, twist_body: [0.0, 0.3, 0.0]}     # +y (r, lateral rolling)
    - {until_s: 20.0, twist_body: [0.0, 0.0, 0.0]}
    - {until_s: 24.0, twist_body: [0.0, -0.15, 0.0]}   # -y
    - {until_s: 26.0, twist_body: [0.0, 0.0, 0.0]}
    - {until_s: 31.0, twist_body: [0.0, 0.0, 0.6]}     # turn in place, 3 rad (r / (L + l))
    - {until_s: 33.0, twist_body: [0.0, 0.0, 0.0]}
    - {until_s: 38.0, twist_body: [0.0, 0.0, -0.3]}    # turn back at half rate, 1.5 rad
    - {until_s: 40.0, twist_body: [0.0, 0.0, 0.0]}
    - {until_s: 44.0, twist_body: [0.2, 0.2, 0.0]}     # diagonal (two wheels only)
    - {until_s: 46.0, twist_body: [0.0, 0.0, 0.0]}
    - {until_s: 50.0, twist_body: [-0.2, 0.2, 0.0]}    # the other diagonal
    - {until_s: 52.0, twist_body: [0.0, 0.0, 0.0]}
    - {until_s: 57.0, twist_body: [0.2, 0.0, 0.4]}     # arc: translation while turning
    - {until_s: 58.0, twist_body: [0.0, 0.0, 0.0]}

initial_pose: [0.0, 0.0, 0.0]    # the base starts on the reference [m, m, rad]

# disturbance: none (a clear floor). robot, mpc, limits and observers: the defaults
# (`mwmr params mpc_node`); the nominal robot is what the calibration corrects.
