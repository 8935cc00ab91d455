# rukf_estimator on a real robot: one /joint_states with many joints, the drive reporting measured effort.
#   ros2 run rukf_ros rukf_estimator --ros-args --params-file rukf_estimator_robot.yaml \
#       -r /motor/encoder:=/joint_states
# The estimator picks `joint_name` out of every message and ignores the other joints; `torque_source: effort`
# takes the torque applied over each interval from that joint's effort (N m) - the torque command topic is
# not needed. Set J, counts_per_rev (or measurement_variance) and omega_s to your motor; every other parameter
# keeps its default (docs/ros_interface.md).
rukf_estimator:
  ros__parameters:
    joint_name: wrist_motor
    torque_source: effort
    J: 0.01                      # kg m^2: the motor's inertia as seen by the joint
    counts_per_rev: 4096         # encoder resolution: sets the angle measurement variance
    omega_s: 2.4                 # rad/s: Stribeck velocity of the friction model
    use_sim_time: false
