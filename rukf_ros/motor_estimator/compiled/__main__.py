"""``python -m rukf_ros.motor_estimator.compiled``: compile (or load from the cache) the estimation kernels now, so
that the first node start, replay or experiment does not. Prints one line when it had to compile; silent when the
cache was already there (the set-up script runs it at every start)."""
import sys

from . import available, unavailable_reason, warm_up_report


def main() -> int:
    """Compile (or load) the kernels; returns the exit status (0, also without numba)."""
    if not available():
        print(f'rukf_ros: {unavailable_reason()}; the estimators will run on the numpy reference path',
              file=sys.stderr)
        return 0
    report = warm_up_report()
    if report.compiled:
        print(f'rukf_ros: compiled the estimation kernels in {report.seconds:.0f} s (cached from now on)',
              file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
