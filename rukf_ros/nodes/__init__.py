"""The ROS 2 layer: thin nodes that own parameters, topics, clocks and diagnostics and call the core.

One module per node -- ``motor_sim``, ``rukf_estimator``, ``controller``, ``recorder`` -- plus what
they share: ``base`` (the node prologue: parameters from one table, unknown ones refused,
``/diagnostics``, the start-up line), ``runtime`` (process ``main``, signals, stats line on exit),
``parameters`` (declared, described, validated parameters), ``qos``, ``topics`` (names and the
endpoint rows), ``interface`` (docs/ros_interface.md from the tables), ``joint_state`` (message reading
with input checks), ``direct_take`` (waiting messages taken past the executor), ``diagnostics``, ``stats``.
"""
