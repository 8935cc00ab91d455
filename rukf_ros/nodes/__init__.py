"""The ROS 2 layer: thin nodes that own parameters, topics, clocks and diagnostics and call the core.

One module per node -- ``motor_sim``, ``rukf_estimator``, ``controller`` (and the bag layer's
``recorder``) -- plus what they share: ``runtime`` (node base class, process ``main``, signals,
stats line on exit), ``parameters`` (declared, described, validated parameters), ``qos``,
``topics``, ``joint_state`` (message reading with input checks), ``diagnostics``, ``stats``.
"""
