# motor_sim: the simulated motor (the project's motor numbers, docs/algorithms.md), its encoder and the clock.
# `ros2 run rukf_ros motor_sim --ros-args --params-file config/motor_sim.yaml`
# Every parameter, its range and meaning: docs/ros_interface.md.
motor_sim:
  ros__parameters:
    joint_name: motor_joint
    sample_rate: 1000.0          # Hz
    real_time_factor: 1.0        # <= 0: lock-step, as fast as the graph answers (rukf-closed-loop default)
    publish_clock: true          # drive /clock; stamps are simulated time from start_time
    clock_decimation: 1          # /clock every n-th sample; > 1: coarser time for the others (runner: 10 in unrecorded lock-step)
    start_time: 0.0              # s
    duration: 0.0                # simulated s, then exit; 0 = until stopped
    command_timeout: 1.0         # lock-step wait per sample for the torque command (wall s)
    max_command_age: 0.003       # drive command timeout (s of its own time): brake past it; inside the PD loop's delay margin; 0 = off
    timeout_brake_damping: 1.0   # N m s/rad on the encoder velocity while timed out (a quick stop); 0 = zero torque
    J: 0.01                      # kg m^2
    alpha: [0.3, 0.2, 0.02]      # N m, N m, N m s/rad
    omega_s: 2.4                 # rad/s
    substep: 0.0001              # s, plant integration step
    counts_per_rev: 4096
    initial_theta: 0.0
    initial_omega: 0.0
    max_torque: 50.0             # N m, actuator limit: larger commands are clamped (and counted)
    disturbance_std: 0.005       # N m, white torque disturbance held over each sample
    seed: 0
    wait_for_subscribers: []     # e.g. ["/motor/encoder:2"]; the closed-loop runner fills these in
    wait_for_publishers: []
    startup_timeout: 30.0
    settle_time: 0.2
    diagnostics_period: 1.0
