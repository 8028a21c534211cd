# Reference trajectory publisher (reference/trajectory, reference/odom).
# Real-time mode by default (timer at sample_time_s); mwmr sim switches lockstep on.
reference_node:
  ros__parameters:
    scenario: rectangle
    run_index: 1
    sample_time_s: 0.1
    lockstep: false
    horizon_steps: 10
