"""rukf-closed-loop: the whole simulated closed loop as separate ROS 2 processes, then a summary.

    rukf-closed-loop                         # 60 s of simulated time, lock-step, default configs, recorded
    rukf-closed-loop --duration 10 --estimator ukf --no-record
    rukf-closed-loop --real-time-factor 1.0  # paced at wall-clock speed, for use with a live graph
    rukf-closed-loop --set controller.kp=50.0 --set rukf_estimator.omega_s=0.01

The processes are started and stopped by :mod:`rukf_ros.runner.orchestration` (``ros2 launch`` users:
launch/closed_loop.launch.py starts the same graph), an in-process monitor
(:mod:`rukf_ros.runner.monitor`) measures the tracking error, and :mod:`rukf_ros.runner.summary` reports
tracking RMS, the final alpha estimate against the truth, messages published/received per topic (losses
reported) and where the recording went. Exit code 0 only if every node exited with 0 and nothing was
lost.

Output: ``runs/<timestamp>/`` (``--output``) holds ``bag/`` (the recording), ``logs/`` (each node's
stdout/stderr) and ``summary.json``.
"""
import argparse
import math
import sys
from pathlib import Path

from rukf_ros.command_line.arguments import OneLineParser
from rukf_ros.motor_estimator.friction_estimator import ESTIMATORS
from rukf_ros.runner.orchestration import (
    COMPOSE_CHOICES,
    EXIT_BAD_INPUT,
    RECORDER_PLACES,
    RunnerError,
    configured_estimator,
    run,
)
from rukf_ros.runner.summary import print_summary, succeeded

__all__ = ['build_parser', 'main', 'print_summary', 'run', 'succeeded']


def _number(minimum: float, *, inclusive: bool, kind=float):
    """An argparse type: a finite number above ``minimum`` (or equal to it, ``inclusive``). Its refusals have
    their own words (``-1 must be finite and > 0``), not those of :mod:`rukf_ros.command_line.arguments`."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not a number') from None
        if not math.isfinite(value) or value < minimum or (value == minimum and not inclusive):
            raise argparse.ArgumentTypeError(f'{text} must be finite and {">=" if inclusive else ">"} {minimum:g}')
        return value
    return parse


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog='rukf-closed-loop', description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=_number(0.0, inclusive=False), default=60.0,
                        help='simulated seconds (default 60)')
    parser.add_argument('--real-time-factor', type=_number(-math.inf, inclusive=False), default=0.0,
                        help='<= 0: lock-step, as fast as the graph answers (default); 1.0: real time')
    parser.add_argument('--clock', choices=('sim', 'wall'), default='sim',
                        help='sim: motor_sim drives /clock and every node uses simulated time '
                             '(default); wall: stamps from the system clock, as with a live graph '
                             '(needs --real-time-factor 1)')
    estimator, horizon = configured_estimator()     # the defaults are the config file's: read, not written here
    parser.add_argument('--estimator', choices=ESTIMATORS, default=None,
                        help=f'filter (default: config/rukf_estimator.yaml, {estimator})')
    parser.add_argument('--horizon', type=_number(1, inclusive=True, kind=int), default=None,
                        help=f'window horizon h (default: config/rukf_estimator.yaml, {horizon})')
    parser.add_argument('--output', type=Path, default=None,
                        help='run folder (default runs/<timestamp>); the bag goes to <output>/bag')
    parser.add_argument('--no-record', action='store_true', help='do not start the recorder')
    parser.add_argument('--config-dir', type=Path, default=None,
                        help='folder with motor_sim.yaml, rukf_estimator.yaml, controller.yaml')
    parser.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                        help='override a node parameter (repeatable), e.g. controller.kp=50.0')
    parser.add_argument('--compose', nargs='?', const='estimation', default=None, choices=COMPOSE_CHOICES,
                        help='nodes of one process, one executor, messages between them stay in the process: '
                             '"estimation" (the value when none is given): rukf_estimator, controller and '
                             'recorder (estimation_container); "all": motor_sim, rukf_estimator and '
                             'controller (closed_loop_container; the recorder stays a process of its own)')
    parser.add_argument('--recorder', choices=RECORDER_PLACES, default=None,
                        help='with --compose all or fused: "loop" runs the recorder as a node of the loop\'s process '
                             '(its own thread; the default with fused), "process" in a process of its own (the '
                             'default otherwise)')
    parser.add_argument('--prefix', action='append', default=[], metavar='NODE=COMMAND',
                        help='start NODE through COMMAND (repeatable), e.g. motor_sim="taskset -c 1" or '
                             'motor_sim="ip netns exec host_a"')
    parser.add_argument('--startup-timeout', type=_number(0.0, inclusive=False), default=60.0,
                        help='wall seconds for the graph to come up (default 60)')
    parser.add_argument('--drain', type=_number(0.0, inclusive=True), default=1.0,
                        help='wall seconds between motor_sim ending and stopping the others (default 1)')
    parser.add_argument('--quiet', action='store_true', help='no progress lines')
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        summary = run(args)
    except RunnerError as exc:
        print(f'rukf-closed-loop: {exc}', file=sys.stderr, flush=True)
        return EXIT_BAD_INPUT
    print_summary(summary)
    return 0 if succeeded(summary) else 1


if __name__ == '__main__':
    sys.exit(main())
