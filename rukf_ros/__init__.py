"""rukf_ros: receding-horizon unscented Kalman filtering of systems with discontinuous dynamics.

Layers (the folder tree is the architecture):

- ``rukf_ros.estimation``  sigma points, unscented transform, UKF, receding-horizon UKF
- ``rukf_ros.dynamics``    Filippov vector field and integrator, Stribeck friction, DC motor, encoder,
  the estimator's process models
- ``rukf_ros.control``     reference trajectory, PD + friction-compensation law
- ``rukf_ros.experiment``  the paper's closed-loop experiment offline, its report and CLI
- ``rukf_ros.nodes``       ROS 2 nodes (the only place besides ``bag`` and ``launch`` that imports rclpy)
- ``rukf_ros.bag``         rosbag2 (MCAP) record / read / play / replay / plot / recover
- ``rukf_ros.launch``      the closed-loop runner (separate processes, no launch files needed)

The numerical layers import only numpy/scipy.
"""

__version__ = '0.1.0'
