"""rosbag2 storage (metadata.yaml version 9 + MCAP): writing, reading and salvaging bags, no rclpy.

* ``metadata``        the metadata.yaml model, writer and Jazzy's version-9 checks
* ``types``           Jazzy message definitions and RIHS01 type hashes (rosbags typestore)
* ``writer``          BagWriter: small flushed chunks, splits, metadata at open/split/close
* ``mcap_scan``       truncation-tolerant MCAP record scanner
* ``reader``          BagReader: validated reading, JointState topics as numpy arrays
* ``recover``         salvage of a bag cut short or damaged (``rukf-bag recover``)
* ``synthetic``       closed-form bags for tests and benchmarks

Messages are encoded and decoded by :mod:`rukf_ros.cdr` (below this layer). The recorder node
(:mod:`rukf_ros.nodes.recorder`) writes through this layer; the ``rukf-bag`` tools are in :mod:`rukf_ros.bag_tools`.
"""
