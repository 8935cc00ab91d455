"""Run the rukf_ros benchmarks and print their figures.

    python -m benchmarks.run                 # every section
    python -m benchmarks.run estimation      # one or more sections by name
    python -m benchmarks.run --quick         # fewer repetitions (a smoke run)

Each section is a module of this package with a ``run(quick: bool) -> None`` function that prints a
table; sections compare implementations side by side in one run and print ratios, because absolute
timings on a shared 2-core machine are noisy. Nothing here is asserted or gated in CI.
"""
import argparse
import importlib
import os
import platform
import sys
import time

SECTIONS = ('compiled', 'estimation', 'dynamics', 'closed_loop', 'late_commands', 'ros_pipeline', 'node_cost',
            'realtime', 'bag')


def _machine_line():
    return (f'{time.strftime("%Y-%m-%d")}  {platform.machine()}  {os.cpu_count()} cores  '
            f'python {platform.python_version()}')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('sections', nargs='*', choices=[[], *SECTIONS], default=[],
                        metavar='SECTION', help=f'any of {", ".join(SECTIONS)} (default: all)')
    parser.add_argument('--quick', action='store_true', help='fewer repetitions')
    args = parser.parse_args(argv)
    print(f'# rukf_ros benchmarks  {_machine_line()}')
    for name in args.sections or SECTIONS:
        try:
            module = importlib.import_module(f'benchmarks.{name}')
        except ModuleNotFoundError as exc:
            print(f'\n## {name}: not available ({exc})')
            continue
        print(f'\n## {name}')
        sys.stdout.flush()
        module.run(quick=args.quick)
    return 0


if __name__ == '__main__':
    sys.exit(main())
