# rukf_estimator on a real robot: one /joint_states with many joints, the drive reporting measured effort.
#   ros2 run rukf_ros rukf_estimator --ros-args --params-file rukf_estimator_robot.yaml \
#       -r /motor/encoder:=/joint_states
# The estimator picks `joint_name` out of every message and ignores the other joints; `torque_source: effort`
# takes the torque applied over each interval from that joint's effort (N m) - the torque command topic is
# not needed. Set J and counts_per_rev (or measurement_variance) to your motor. A real motor's Stribeck velocity
# is rarely known, so it is estimated here (estimate_omega_s, from omega_s as the first guess): in the project's
# multi-seed study (docs/paper_report/omega_s.md) the estimate reached 10 % of the truth within 10-16 s from a
# 240-fold error and cut the tracking error by 51-58 % against a wrong fixed value; if you know omega_s, set it and
# estimate_omega_s: false, which tracked 3-10 % better still. Every other parameter keeps its default
# (docs/ros_interface.md).
rukf_estimator:
  ros__parameters:
    joint_name: wrist_motor
    torque_source: effort
    J: 0.01                      # kg m^2: the motor's inertia as seen by the joint
    counts_per_rev: 4096         # encoder resolution: sets the angle measurement variance
    estimate_omega_s: true       # estimate the Stribeck velocity (within omega_s_min..omega_s_max, 1e-3..100 rad/s)
    omega_s: 1.0                 # rad/s: its first guess
    use_sim_time: false
