"""Containers: several rukf_ros nodes as separate nodes in ONE process, the ROS 2 way of composing what must be
fast: one context, one executor, so their messages to each other never leave the process.

``estimation_container``: rukf_estimator and controller (and, with ``--record``, the recorder); an estimate
reaches the controller without leaving the process.
``closed_loop_container``: motor_sim, rukf_estimator and controller (and, with ``--record``, the recorder):
the whole sample loop -- encoder sample, estimate, torque command -- in one process, the way a drive's
hardware interface and its controllers share one process (ros2_control's controller manager). motor_sim's
sample loop spins the executor, so every callback of the three runs on that thread.

    ros2 run rukf_ros estimation_container --ros-args --params-file rukf_estimator.yaml \\
        --params-file controller.yaml -p use_sim_time:=true
    ros2 run rukf_ros estimation_container --record --ros-args -p recorder:output:=run1 ...
    ros2 run rukf_ros closed_loop_container --ros-args --params-file motor_sim.yaml \
        --params-file rukf_estimator.yaml --params-file controller.yaml -p motor_sim:real_time_factor:=1.0

The nodes are the same classes as the separate executables, with the same parameters, topics and
``RUKF_STATS`` lines (one per node); a parameter meant for one of them is ``-p <node>:<name>:=<value>`` or its
section of a parameter file. All of them run on one clock: motor_sim's when it is there, else the
``use_sim_time`` given to any of them; a contradicting ``use_sim_time`` is refused (shared_clock).
The recorder keeps its own spin thread (it takes messages in batches and sleeps
between them), on the same context.
"""
import sys
from collections.abc import Sequence

from rukf_ros.nodes.controller import ControllerNode
from rukf_ros.nodes.rukf_estimator import EstimatorNode
from rukf_ros.nodes.runtime import run_nodes

RECORD_FLAG = '--record'


def run_container(node_classes, args: Sequence[str] | None = None, wire=None) -> int:
    """Run ``node_classes`` in one process; ``--record`` (before ``--ros-args``) adds the recorder; ``wire``:
    run_nodes' hook that links the nodes in the process (fused_loop)."""
    argv: list[str] = list(sys.argv if args is None else args)
    ros_start = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    record = RECORD_FLAG in argv[:ros_start]
    argv = [a for i, a in enumerate(argv) if not (i < ros_start and a == RECORD_FLAG)]
    own_thread = []
    if record:
        from rukf_ros.nodes.recorder import Recorder
        own_thread.append(Recorder)
    return run_nodes(node_classes, argv, own_thread=own_thread, wire=wire)


def main(args: Sequence[str] | None = None) -> int:
    """estimation_container."""
    return run_container([EstimatorNode, ControllerNode], args)


def closed_loop_main(args: Sequence[str] | None = None) -> int:
    """closed_loop_container."""
    from rukf_ros.nodes.motor_sim import MotorSimNode
    return run_container([MotorSimNode, EstimatorNode, ControllerNode], args)


if __name__ == '__main__':
    sys.exit(main())
