"""The paper's Section 4 experiment offline: the friction estimator assembly, the closed loop, traces,
metrics, the paper report and the ``rukf-experiment`` CLI (numpy/scipy/matplotlib only, no rclpy).

``FrictionEstimator`` / ``FrictionEstimatorConfig`` (``friction_estimator.py``) are shared with the ROS
estimator node and the bag replay tool.
"""
