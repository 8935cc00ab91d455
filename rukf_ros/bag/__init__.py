"""rosbag2 (metadata.yaml version 9 + MCAP) recording, reading, replay and tools.

* ``metadata``        the metadata.yaml model, writer and Jazzy's version-9 checks
* ``types``           Jazzy message definitions and RIHS01 type hashes (rosbags typestore)
* ``joint_state_cdr`` fast CDR codec for sensor_msgs/JointState
* ``writer``          BagWriter: small flushed chunks, splits, metadata at open/split/close
* ``mcap_scan``       truncation-tolerant MCAP record scanner
* ``reader``          BagReader: validated reading, JointState topics as numpy arrays
* ``recover``, ``info``, ``replay``, ``play``, ``plot``, ``cli``: the ``rukf-bag`` commands
* ``synthetic``       closed-form bags for tests and benchmarks

The recorder node is :mod:`rukf_ros.nodes.recorder`. Only ``play`` imports rclpy.
"""
