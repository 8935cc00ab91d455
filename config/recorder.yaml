# recorder: records the closed loop into a rosbag2 MCAP bag (metadata.yaml version 9).
# `ros2 run rukf_ros recorder --ros-args --params-file config/recorder.yaml -p output:=bags/my_run`
# Every parameter, its range and meaning: docs/ros_interface.md.
recorder:
  ros__parameters:
    output: ''                  # bag directory to create; empty: rukf_bag_<date>_<time>
    topics: []                  # empty: /motor/encoder /motor/true_state /motor/torque_command
                                # /rukf/state_estimate /rukf/friction_parameters /controller/reference
                                # /diagnostics /clock
    compression: zstd           # MCAP chunk compression: zstd, lz4 or none
    chunk_size: 262144          # bytes per chunk
    flush_interval: 0.5         # s between chunk flush + fsync = the most a SIGKILL can lose
    max_bag_size: 0             # bytes per .mcap file before splitting; 0 = one file
    max_bag_duration: 0.0       # s per .mcap file before splitting; 0 = one file
    queue_depth: 10000          # KEEP_LAST depth of each subscription (as deep as the writers' history)
    batch_period: 0.005         # s between takes: messages queue up and are taken in one go
    discovery_period: 0.1       # s between looks for publishers of topics not yet subscribed
    drain_time: 0.3             # s of taking queued messages after SIGINT/SIGTERM
    use_sim_time: false         # true: receive times in simulated time (/clock); the runner sets it
