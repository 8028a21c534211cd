# MCAP recorder (rosbag2 layout). output must be a new file; topics empty = every topic.
recorder_node:
  ros__parameters:
    output: mwmr.mcap
    topics: ['']
    exclude: [/rosout, /parameter_events]
    compression: zstd
    chunk_size_bytes: 262144
    flush_period_s: 0.5
    discovery_period_s: 0.2
