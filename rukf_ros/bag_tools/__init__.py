"""The ``rukf-bag`` tools over rosbag2 MCAP bags: ``info``, ``replay`` (estimator offline), ``play`` (into a
live graph, rclpy), ``plot`` and the ``cli`` that dispatches to them (``recover`` lives with the storage
layer in :mod:`rukf_ros.bag`)."""
