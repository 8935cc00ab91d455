"""Starting the graph from Python, without ``ros2 launch``: ``closed_loop`` (the ``rukf-closed-loop`` runner
of the main job) and ``processes`` (node subprocesses, shared with the tests)."""
