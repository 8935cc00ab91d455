"""Starting the graph from Python (the ``rukf-closed-loop`` runner of the main job), one job per module:

* ``closed_loop``    the command line (``rukf-closed-loop``): options, ``main``
* ``orchestration``  which node processes start in which order with which parameters, and their stop
* ``monitor``        the runner's in-process monitor node (true state and reference: the tracking error)
* ``summary``        message accounting, figures, the printed report and the verdict
* ``processes``      node subprocesses: start, watch, stop, collect stats (shared with the tests)

``ros2 launch rukf_ros closed_loop.launch.py`` starts the same nodes (launch/, docs/launch.md).
"""
