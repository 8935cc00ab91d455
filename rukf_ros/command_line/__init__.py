"""What the command-line tools share, written once (argparse only, nothing of rukf_ros, no ROS):
:mod:`~rukf_ros.command_line.arguments`, the options' value types and the parsers whose usage errors are one
line. ``rukf-experiment``, ``rukf-bag`` and ``rukf-closed-loop`` build their parsers from it."""
