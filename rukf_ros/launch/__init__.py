"""Starting the graph without launch files: ``closed_loop`` (the ``rukf-closed-loop`` runner) and
``processes`` (node subprocesses, shared with the tests)."""
