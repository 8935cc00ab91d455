# rukf_estimator on a real robot: one /joint_states with many joints, any rate, any QoS.
#   ros2 run rukf_ros rukf_estimator --ros-args --params-file rukf_estimator_robot.yaml \
#       -r /motor/encoder:=/joint_states
# The estimator picks `joint_name` out of every message and ignores the other joints. `torque_source: auto`
# takes the torque applied over each interval from that joint's effort (N m) when the drive reports one (an
# empty effort array or NaN, as ros2_control writes for a missing interface, means "not reported": then the
# command topic is used, and with neither the angle and velocity are still published but no friction
# parameters). `input_qos: best_effort` matches the sensor-data (BEST_EFFORT) publishers robot drivers use, and
# RELIABLE ones too. The stream's rate is learned from its stamps (`input_period: 0`; set it to count against a
# fixed interval): samples_missed and the diagnostics' input_rate_hz are against it; the filter steps by the
# stamps whatever the rate (dt is only the step before the first sample). Set J and counts_per_rev (or
# measurement_variance) to your motor. A joint that wraps at +-pi (a continuous joint): continuous_joint: true.
# A real motor's Stribeck velocity is rarely known, so it is estimated here (estimate_omega_s, from omega_s as
# the first guess): in the project's multi-seed study (docs/paper_report/omega_s.md) the estimate reached 10 % of
# the truth within 10-16 s from a 240-fold error and cut the tracking error by 51-58 % against a wrong fixed
# value; if you know omega_s, set it and estimate_omega_s: false, which tracked 3-10 % better still. It needs the
# joint at rest (or slow) at start: a joint already moving then is estimated with omega_s fixed at the first
# guess (a WARN says so). Every other parameter keeps its default (docs/ros_interface.md).
rukf_estimator:
  ros__parameters:
    joint_name: wrist_motor
    torque_source: auto          # effort when reported, else the command topic
    input_qos: best_effort       # matches BEST_EFFORT (sensor data) and RELIABLE publishers
    input_period: 0.0            # s: learned from the stream (100-1000 Hz, jitter); or the driver's period
    J: 0.01                      # kg m^2: the motor's inertia as seen by the joint
    counts_per_rev: 4096         # encoder resolution: sets the angle measurement variance
    estimate_omega_s: true       # estimate the Stribeck velocity (within omega_s_min..omega_s_max, 1e-3..100 rad/s)
    omega_s: 1.0                 # rad/s: its first guess
    use_sim_time: false
