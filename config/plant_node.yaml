# Simulated base. Lockstep by default (deterministic); set lockstep: false for a wall-clock plant.
# Units: SI, radians. duration_s 0 = the scenario's duration.
plant_node:
  ros__parameters:
    scenario: rectangle
    run_index: 1
    lockstep: true
    duration_s: 0.0
    expected_odom_subscribers: 2
    plant:
      rk4_substeps: 2
      wheel_radius_scale: 1.0
      half_length_scale: 1.0
      half_width_scale: 1.0
      odom_position_noise_std_m: 0.0
      odom_yaw_noise_std_rad: 0.0
      wheel_lag_time_constant_s: 0.0
      seed: 0
