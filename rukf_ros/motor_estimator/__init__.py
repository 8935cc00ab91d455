"""The motor's online estimator, shared by the ROS estimator node, the bag tools and the offline experiment.

* ``friction_estimator``  FrictionEstimatorConfig and FrictionEstimator: filter, process model and noise
  settings assembled in one place; one encoder sample (and the torque applied before it) per step.
* ``input_rules``         InputRules: which samples reach the estimator, paired with which torque, from which
  state (stamp classes, torque pairing, NIS gate, resets re-initialised from the data, filter health);
  the estimator node, ``rukf-bag replay`` and lock-step ``play`` all run it.
* ``stamp_rules``         StampRules: the stamp part of those rules alone (lock-step ``play`` runs it).
* ``nis_monitor``         NisMonitor: the filter's consistency from its NIS (the chi-square band).

numpy/scipy only, no rclpy: it sits above the numerical core (estimation, dynamics, control) and below
everything that runs it.
"""
