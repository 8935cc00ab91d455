"""estimation_container: rukf_estimator and controller (and, with ``--record``, the recorder) as separate nodes
in ONE process, the ROS 2 way of composing what must be fast: one context, one executor for the estimator and
the controller, so an estimate reaches the controller without leaving the process.

    ros2 run rukf_ros estimation_container --ros-args --params-file rukf_estimator.yaml \\
        --params-file controller.yaml -p use_sim_time:=true
    ros2 run rukf_ros estimation_container --record --ros-args -p recorder:output:=run1 ...

The nodes are the same classes as the separate executables, with the same parameters, topics and
``RUKF_STATS`` lines (one per node); a parameter meant for one of them is ``-p <node>:<name>:=<value>`` or its
section of a parameter file. The recorder keeps its own spin thread (it takes messages in batches and sleeps
between them), on the same context.
"""
import sys
from typing import List, Optional, Sequence

from rukf_ros.nodes.controller import ControllerNode
from rukf_ros.nodes.rukf_estimator import EstimatorNode
from rukf_ros.nodes.runtime import run_nodes

RECORD_FLAG = '--record'


def main(args: Optional[Sequence[str]] = None) -> int:
    argv: List[str] = list(sys.argv if args is None else args)
    ros_start = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    record = RECORD_FLAG in argv[:ros_start]
    argv = [a for i, a in enumerate(argv) if not (i < ros_start and a == RECORD_FLAG)]
    own_thread = []
    if record:
        from rukf_ros.nodes.recorder import Recorder
        own_thread.append(Recorder)
    return run_nodes([EstimatorNode, ControllerNode], argv, own_thread=own_thread)


if __name__ == '__main__':
    sys.exit(main())
