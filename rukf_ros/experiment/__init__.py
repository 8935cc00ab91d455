"""The paper's Section 4 experiment offline: the closed loop, traces, metrics, the paper report and the
``rukf-experiment`` CLI (numpy/scipy/matplotlib only, no rclpy). The estimator it runs is
:class:`rukf_ros.motor_estimator.FrictionEstimator`, the same one the ROS node and the bag replay use.
"""
