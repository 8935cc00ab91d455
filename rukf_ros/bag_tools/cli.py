"""``rukf-bag``: inspect, play, replay, plot and recover rosbag2 MCAP bags.

    rukf-bag info BAG
    rukf-bag play BAG [--rate R] [--loop] [--topics T ...] [--remap FROM:=TO ...] [--lock-step]
    rukf-bag replay BAG [--output NEW_BAG] [--estimator rukf|ukf] [--horizon H]
    rukf-bag plot BAG [--output DIR]
    rukf-bag tune BAG [--output PARAMS.yaml] [--fit velocity_noise_density,alpha_noise_scale,measurement_variance]
    rukf-bag recover BAG

Every failure is one line on stderr, ``rukf-bag <command>: <file>: <problem>``, and a non-zero exit
status (2 for a bad bag or bad arguments; a damaged or cut-off file says so and suggests ``recover``);
the input bag is never modified (except by ``recover``, whose job that is). ``info`` exits 1 when the
bag reads but its metadata.yaml counts disagree with the files.
"""
import os

# The estimator's matrices are tiny: BLAS threads only contend (see rukf_ros.estimation.blas_threads).
# Must precede the first numpy import.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import argparse  # noqa: E402
import sys  # noqa: E402

from rukf_ros.bag.errors import BagError  # noqa: E402
from rukf_ros.command_line.arguments import OneLineParser, non_negative_float  # noqa: E402

EXIT_BAD_INPUT = 2


def _progress_bar(total=None, unit='msg', desc=''):
    from tqdm import tqdm
    return tqdm(total=total, unit=unit, desc=desc, file=sys.stderr, disable=None, leave=False,
                unit_scale=True, dynamic_ncols=True)


def _cmd_info(args):
    from .info import summarize
    with _progress_bar(desc='reading') as bar:
        summary = summarize(args.bag, progress=lambda n: bar.update(n - bar.n))
    print(summary.text())
    return 1 if summary.problems else 0


def _cmd_recover(args):
    from rukf_ros.bag.recover import recover
    with _progress_bar(unit='file', desc='recovering') as bar:
        report = recover(args.bag, progress=lambda done, total: (setattr(bar, 'total', total),
                                                                 bar.update(done - bar.n)))
    print(report.summary())
    return 0


def _cmd_replay(args):
    from .replay import main_replay
    return main_replay(args, _progress_bar)


def _cmd_play(args):
    from .play import main_play
    return main_play(args, _progress_bar)


def _cmd_tune(args):
    from .tune import main_tune
    return main_tune(args, _progress_bar)


def _fit_names(text):
    from rukf_ros.motor_estimator.tuning import PARAMETERS
    names = tuple(dict.fromkeys(n.strip() for n in text.split(',') if n.strip()))
    unknown = [n for n in names if n not in PARAMETERS]
    if not names or unknown:
        raise argparse.ArgumentTypeError(f'expected a comma-separated subset of {",".join(PARAMETERS)}, got {text!r}')
    return names


def _cmd_plot(args):
    from .plot import main_plot
    return main_plot(args)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog='rukf-bag', description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    _add_info(sub)
    _add_recover(sub)
    _add_replay(sub)
    _add_tune(sub)
    _add_play(sub)
    _add_plot(sub)
    return parser


def _add_info(sub):
    """``info``: what a bag holds."""
    p = sub.add_parser('info', help='topics, types, counts, duration and rate per topic')
    p.add_argument('bag', help='bag directory (holding metadata.yaml)')
    p.set_defaults(func=_cmd_info)


def _add_recover(sub):
    """``recover``: a bag after a crash."""
    p = sub.add_parser('recover', help='rebuild metadata.yaml (and complete the .mcap files) after a crash')
    p.add_argument('bag')
    p.set_defaults(func=_cmd_recover)


def _add_replay(sub):
    """``replay``: the estimator offline over a bag."""
    p = sub.add_parser('replay', help='run the estimator offline over a bag, write a new bag, compare')
    p.add_argument('bag')
    p.add_argument('--output', '-o', help='new bag directory (default: <bag>_replay)')
    p.add_argument('--config', help='estimator settings: a ROS parameter file such as '
                   'config/rukf_estimator.yaml, or a plain mapping of FrictionEstimatorConfig fields '
                   '(default: the FrictionEstimatorConfig defaults, which that file repeats)')
    p.add_argument('--estimator', choices=('irukf', 'rukf', 'ukf'), help='override the filter')
    p.add_argument('--horizon', type=int, help='override the RUKF horizon h')
    p.add_argument('--omega-s', type=float, dest='omega_s', help="override the estimator's Stribeck velocity")
    p.add_argument('--backend', choices=('compiled', 'reference'),
                   help='override how the filter runs: compiled (numba, the default) or reference (numpy)')
    p.add_argument('--estimates-only', action='store_true',
                   help='write only the encoder and the new estimates (faster), not a copy of every topic')
    p.add_argument('--encoder-topic', default='/motor/encoder')
    p.add_argument('--torque-topic', default='/motor/torque_command')
    p.add_argument('--estimate-topic', default='/rukf/state_estimate')
    p.add_argument('--parameters-topic', default='/rukf/friction_parameters')
    p.add_argument('--overwrite', action='store_true', help='replace an existing output bag')
    p.set_defaults(func=_cmd_replay)


def _add_tune(sub):
    """``tune``: noise densities fitted to a bag."""
    p = sub.add_parser('tune', help='fit the noise densities to a bag (innovation likelihood), write a params YAML')
    p.add_argument('bag')
    p.add_argument('--output', '-o', help='parameter file to write (default: <bag>_tuned.yaml beside the bag)')
    p.add_argument('--config', help='starting estimator settings (as for replay; default: the defaults)')
    p.add_argument('--estimator', choices=('ukf', 'irukf', 'rukf'), default='ukf',
                   help='filter to fit with (default ukf: the cheapest; the densities apply to every filter)')
    p.add_argument('--backend', choices=('compiled', 'reference'), help='override how the filter runs')
    p.add_argument('--fit', type=_fit_names, default=('velocity_noise_density', 'alpha_noise_scale',
                                                      'measurement_variance'),
                   help='comma-separated settings to fit, of velocity_noise_density, alpha_noise_scale, '
                        'measurement_variance, J, omega_s (default: the first three)')
    p.add_argument('--skip', type=non_negative_float, default=1.0,
                   help='seconds at the start not counted (the initial estimate settling; default 1)')
    p.add_argument('--encoder-topic', default='/motor/encoder')
    p.add_argument('--torque-topic', default='/motor/torque_command')
    p.add_argument('--overwrite', action='store_true', help='replace an existing parameter file')
    p.set_defaults(func=_cmd_tune)


def _add_play(sub):
    """``play``: a bag published into a live graph."""
    p = sub.add_parser('play', help="publish a bag's topics on their recorded timing")
    p.add_argument('bag')
    p.add_argument('--rate', '-r', type=float, default=1.0, help='playback speed factor (default 1)')
    p.add_argument('--loop', '-l', action='store_true', help='start again at the end')
    p.add_argument('--topics', nargs='+', help='only these topics (default: all but /clock)')
    p.add_argument('--remap', nargs='+', default=[], metavar='FROM:=TO', help='publish FROM as TO')
    p.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    p.add_argument('--clock-topic', default='/clock')
    p.add_argument('--start-delay', type=float, default=None,
                   help='seconds to wait for subscribers before the first message (default 1; with '
                        '--lock-step: at most 15, until the estimator is there)')
    p.add_argument('--lock-step', action='store_true',
                   help='after each encoder sample wait for the live estimate stamped with it')
    p.add_argument('--encoder-topic', default='/motor/encoder')
    p.add_argument('--torque-topic', default='/motor/torque_command',
                   help='lock-step: each sample goes out after the command stamped with the previous one')
    p.add_argument('--estimate-topic', default='/rukf/state_estimate')
    p.add_argument('--lock-step-timeout', type=float, default=2.0,
                   help='seconds to wait for each estimate (default 2)')
    p.add_argument('--lock-step-settle', type=float, default=0.002,
                   help='seconds between the command and the next sample (default 0.002)')
    p.add_argument('--record-estimates', metavar='BAG',
                   help='also record the live estimates answered in lock-step into this new bag')
    p.set_defaults(func=_cmd_play)


def _add_plot(sub):
    """``plot``: figures of a recorded run."""
    p = sub.add_parser('plot', help='PNG figures: tracking, estimated parameters vs truth, friction torque')
    p.add_argument('bag')
    p.add_argument('--output', '-o', help='directory for the PNGs (default: <bag>_plots beside the bag)')
    # Default None, the motor's (plot_bag's default): importing rukf_ros.dynamics here would cost every command
    # numpy's import time.
    p.add_argument('--true-alpha', type=float, nargs=3, default=None, metavar=('A0', 'A1', 'A2'),
                   help="true friction parameters drawn as reference (default: the project's motor, 0.3 0.2 0.02)")
    p.set_defaults(func=_cmd_plot)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BagError as exc:
        print(f'rukf-bag {args.command}: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except (ValueError, OSError) as exc:
        where = getattr(exc, 'filename', None) or args.bag
        print(f'rukf-bag {args.command}: {where}: {" ".join(str(exc).split())}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f'rukf-bag {args.command}: {args.bag}: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
