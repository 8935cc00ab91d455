"""rukf_ros: receding-horizon unscented Kalman filtering of systems with discontinuous dynamics.

Layers, lowest first (the folder tree is the architecture; test/test_layering.py enforces the order):

- ``rukf_ros.estimation``       sigma points, unscented transform, UKF, receding-horizon UKF
- ``rukf_ros.dynamics``         Filippov vector field and integrator, Stribeck friction, DC motor, encoder,
  the estimator's process models
- ``rukf_ros.control``          reference trajectory, PD + friction-compensation law
- ``rukf_ros.motor_estimator``  the motor's online estimator (filter + process model + noise settings)
- ``rukf_ros.experiment``       the paper's closed-loop experiment offline, its report and CLI
- ``rukf_ros.bag``              rosbag2 (MCAP) storage: writer, reader, metadata, recover
- ``rukf_ros.nodes``            ROS 2 nodes
- ``rukf_ros.runner``           the closed-loop runner (separate processes, no launch files needed)
- ``rukf_ros.bag_tools``        the ``rukf-bag`` tools: info, replay, play, plot

Everything up to ``experiment`` imports only numpy/scipy (and matplotlib for plots).
"""

__version__ = '0.1.0'
