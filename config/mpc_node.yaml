# AVPSMO-MPC controller. Structure (horizons, sample time, robot geometry) is read-only;
# weights, bounds and limits can be changed live (validated, rejected with a reason when invalid).
# On a real base: -r wheel_commands:=/your_base/wheel_cmd or publish_controller_commands: true
# with -r controller_commands:=/wheel_velocity_controller/commands and controller_joint_names set.
mpc_node:
  ros__parameters:
    lockstep: false
    use_estimate: true
    robot:
      wheel_radius_m: 0.05
      half_length_m: 0.35
      half_width_m: 0.25
      mass_kg: 20.0
      yaw_inertia_kg_m2: 1.23
      wheel_inertia_kg_m2: 0.000625
      viscous_friction_n_m_s: 0.01
      static_friction_n_m: 0.0
    mpc:
      sample_time_s: 0.1
      prediction_horizon: 5
      control_horizon: 2
      state_weights: [100.0, 100.0, 100.0, 50.0, 50.0, 50.0]
      input_rate_weights: [1.0, 1.0, 1.0, 1.0]
      torque_min_n_m: [-6.0, -6.0, -6.0, -6.0]
      torque_max_n_m: [6.0, 6.0, 6.0, 6.0]
      torque_rate_min_n_m: [-0.5, -0.5, -0.5, -0.5]
      torque_rate_max_n_m: [0.5, 0.5, 0.5, 0.5]
      semi_implicit: true
      osqp_eps_abs: 1.0e-07
      osqp_eps_rel: 1.0e-07
      osqp_max_iter: 4000
      osqp_time_limit_s: 0.0
    limits:
      max_wheel_speed_rad_s: 20.0
      max_wheel_acceleration_rad_s2: 20.0
    odom_timeout_s: 0.5
    reference_timeout_s: 1.0
    estimate_timeout_s: 0.5
    odom_best_effort: false
    publish_controller_commands: false
    wheel_joint_names: [front_left_wheel_joint, front_right_wheel_joint, rear_left_wheel_joint, rear_right_wheel_joint]
    controller_joint_names: [front_left_wheel_joint, front_right_wheel_joint, rear_left_wheel_joint, rear_right_wheel_joint]
