# Disturbance observer. observer: avpsmo | dpsmo | smdo | atsmdo | neso | none.
# Gains of the chosen observer live under its name (paper §6 values). Remap wheel_commands
# to a real base's /joint_states to feed measured wheel speeds: -r wheel_commands:=/joint_states
observer_node:
  ros__parameters:
    observer: avpsmo
    lockstep: false
    robot:
      wheel_radius_m: 0.05
      half_length_m: 0.35
      half_width_m: 0.25
      mass_kg: 20.0
      yaw_inertia_kg_m2: 1.23
      wheel_inertia_kg_m2: 0.000625
      viscous_friction_n_m_s: 0.01
      static_friction_n_m: 0.0
    avpsmo:
      xi: [0.2, 0.2, 0.2]
      varsigma: [0.1, 0.1, 0.1]
      kappa: [0.2, 0.2, 0.2]
      sigma: [0.1, 0.1, 0.1]
      eta1: 1.3
      eta2: 0.3
      eta3: 1.6
      delta: 50.0
      boundary_layer: 1.0
      k1_initial: [3.0, 3.0, 3.0]
      k2_initial: [1.0, 1.0, 1.0]
      k3_initial: [3.0, 3.0, 3.0]
      k4_initial: [1.0, 1.0, 1.0]
    wheel_joint_names: [front_left_wheel_joint, front_right_wheel_joint, rear_left_wheel_joint, rear_right_wheel_joint]
    wheel_timeout_s: 0.5
    odom_best_effort: false
