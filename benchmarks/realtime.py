"""Real time: lock-step speed of each layout, recorded; then the live graph at 1 kHz on the wall clock, on a quiet
machine and with one core kept busy.

First, lock-step and recorded (the main job, ``rukf-closed-loop --duration 30``; quick: 5 s), default estimator,
the layouts side by side in one run, twice, each row with the load average before it: separate processes (the main
job), ``--compose all`` (the loop's nodes in one process exchanging through DDS, recorder process),
``--compose fused`` (one process, one loop, direct hand-over; recorder in the loop's process, its default, and in a
process of its own, ``--recorder process``) and ``--compose fused --no-record`` (the ceiling). Printed: the
real-time factor (simulated over motor_sim's wall time), messages lost, CPU per 1 ms sample of each process (start-up
included) and the ratio to separate processes of the same round. Target (issue 21): separate >= 1.5x (floor 1x),
fused >= 5x.

Then the live runs: ``rukf-closed-loop --real-time-factor 1 --clock wall`` (separate processes; estimator and
controller composed, ``--compose``; the whole loop in one process, ``--compose all``, with the default estimator and
with the UKF; the fast layout, ``--compose fused``) for 60 s (quick: 10 s), default estimator unless said, no
recorder, first with nothing else started by the benchmark, then with a CPU hog: a process of this benchmark that
spins on one core for the whole run (started before the graph, stopped after). Printed per run: the sample rate
held, messages lost, the fraction of torque commands that reached motor_sim after their sample (late), the encoder
-> command latency (p50 / p99 / max), the tracking RMS, the largest |alpha_hat - alpha| / alpha after the run,
whether the run diverged (tracking error above 0.1 rad or alpha_hat off by more than 50 %), the share of samples
motor_sim applied zero torque on for want of a recent command (0-torq%) and of estimates not published for being
too old (unpub%; both docs/launch.md, "When the graph falls behind") and the share of samples the tracking figures
cover (track%: those with a reference of the same stamp); then the hog / quiet ratio of the tracking RMS.

Targets (issue 14): quiet: 0 lost, late <= 0.1 %, latency p99 < 1 ms; hog: no divergence, tracking within 2x
the quiet run, alpha_hat within 10 % after 60 s. The load average before each run is printed: "quiet" only
means the benchmark added nothing; other jobs on the machine count too.
"""
import math
import multiprocessing
import os
import tempfile
from pathlib import Path

from benchmarks.ros_pipeline import _loop  # the runner without a recorder, in a ROS domain of its own

DIVERGED_TRACKING = 0.1      # rad: the reference spans +-2.8 rad, a working loop stays below 1e-3
DIVERGED_ALPHA = 0.5         # relative error of any alpha_hat component
UNTRACKED = 90.0             # % of the samples with a reference below which a run controlled too little to judge


def _spin():
    while True:
        pass


class CpuHog:
    """One process spinning on a core while the ``with`` block runs."""

    def __enter__(self):
        self._process = multiprocessing.get_context('spawn').Process(target=_spin, daemon=True)
        self._process.start()
        return self

    def __exit__(self, *exc):
        self._process.terminate()
        self._process.join(5.0)
        return False


#: (label, runner arguments) of the lock-step comparison, in print order.
LOCK_STEP_LAYOUTS = (
    ('separate (main job)', []),
    ('--compose all', ['--compose', 'all']),
    ('fused, recorder in loop', ['--compose', 'fused']),
    ('fused, recorder process', ['--compose', 'fused', '--recorder', 'process']),
    ('fused, no recorder', ['--compose', 'fused', '--no-record']),
)


def _lock_step(output: Path, seconds: float, extra) -> dict:
    """A recorded lock-step run (unless ``extra`` says --no-record), in this benchmark's ROS domain."""
    from rukf_ros.runner import closed_loop
    parsed = closed_loop.build_parser().parse_args(['--quiet', '--output', str(output), '--duration', str(seconds),
                                                    *extra])
    load = os.getloadavg()[0]
    summary = closed_loop.run(parsed)
    summary['load_before'] = load
    return summary


def lock_step(seconds: float, rounds: int = 2) -> None:
    print(f'lock-step, recorded unless said, {seconds:g} s simulated, default estimator, {rounds} rounds')
    print(f'{"layout":26s} {"load":>5s} {"RTF":>6s} {"x sep":>6s} {"lost":>6s}  CPU ms per sample (start-up included)')
    with tempfile.TemporaryDirectory(prefix='rukf_bench_ls_') as tmp:
        for round_ in range(rounds):
            base = None
            for label, extra in LOCK_STEP_LAYOUTS:
                s = _lock_step(Path(tmp) / f'{round_}_{len(label)}_{extra[-1] if extra else "sep"}', seconds, extra)
                rtf = s.get('real_time_factor_achieved') or math.nan
                base = rtf if base is None else base
                samples = round((s.get('duration_sim') or 0) * 1000)
                cpu = ', '.join(f'{name} {c / samples * 1e3:.2f}' for name, c in (s.get('cpu_seconds') or {}).items()
                                if c is not None and samples)
                print(f'{label:26s} {s["load_before"]:5.1f} {rtf:6.2f} {rtf / base:6.2f} {s["lost_total"]:6d}  {cpu}',
                      flush=True)


def _run(output: Path, seconds: float, extra) -> dict:
    return _loop(output, '--duration', str(seconds), '--real-time-factor', '1.0', '--clock', 'wall', *extra)


def alpha_error(summary: dict) -> float:
    """The largest relative error of the final alpha_hat (NaN without estimates)."""
    final, truth = summary.get('alpha_final'), summary.get('alpha_true')
    if not final or not truth:
        return math.nan
    return max(abs(f - t) / abs(t) for f, t in zip(final, truth))


def diverged(summary: dict) -> bool:
    tracking = summary.get('tracking_max')
    return (tracking is None or not math.isfinite(tracking) or tracking > DIVERGED_TRACKING
            or not alpha_error(summary) <= DIVERGED_ALPHA)


def _row(label: str, s: dict) -> str:
    latency = s.get('command_latency') or {}
    late = s.get('late_fraction')
    return (f'{label:32s} {s["load_before"]:5.1f} {s["sample_rate_achieved"] or 0:8.1f} {s["lost_total"]:6d} '
            f'{(late if late is not None else math.nan) * 100:7.2f} '
            f'{latency.get("p50", math.nan) * 1e3:6.3f} {latency.get("p99", math.nan) * 1e3:6.3f} '
            f'{latency.get("max", math.nan) * 1e3:7.2f} {s["tracking_rms"] * 1e3:9.4f} '
            f'{alpha_error(s) * 100:7.1f} {_verdict(s):>8s} {_share(s, "timed_out_samples"):7.1f} '
            f'{_share(s, "estimates_not_published"):7.1f} {_tracked(s):7.1f}')


def _verdict(s: dict) -> str:
    """yes / no; "no ctrl" when the tracking figures cover under UNTRACKED of the samples (the graph was too
    far behind to control: old data refused, zero torque; nothing diverged, but nothing was tracked either)."""
    if diverged(s):
        return 'yes'
    return 'no ctrl' if not _tracked(s) >= UNTRACKED else 'no'


def _tracked(s: dict) -> float:
    """Percent of the samples with a reference of the same stamp: the tracking figures cover only these (a
    controller that got no estimates publishes no reference for the sample)."""
    samples = round((s.get('duration_sim') or 0) * 1000)
    return (s.get('tracking_samples') or 0) / samples * 100 if samples else math.nan


def _share(s: dict, key: str) -> float:
    """Percent of the samples the rule of ``key`` (summary['behind']) acted on; NaN if not reported."""
    value, samples = (s.get('behind') or {}).get(key), round((s.get('duration_sim') or 0) * 1000)
    return value / samples * 100 if value is not None and samples else math.nan


def run(quick: bool) -> None:
    lock_step(5.0 if quick else 30.0, rounds=1 if quick else 2)
    seconds = 10.0 if quick else 60.0
    print(f'1 kHz on the wall clock for {seconds:g} s, default estimator unless named, no recorder')
    print(f'{"run":32s} {"load":>5s} {"rate Hz":>8s} {"lost":>6s} {"late %":>7s} {"p50 ms":>6s} {"p99 ms":>6s} '
          f'{"max ms":>7s} {"track mrad":>9s} {"α err %":>7s} {"diverged":>8s} {"0-torq%":>7s} {"unpub%":>7s} '
          f'{"track%":>7s}')
    with tempfile.TemporaryDirectory(prefix='rukf_bench_rt_') as tmp:
        tmp = Path(tmp)
        for name, extra in (('separate', []), ('composed', ['--compose']), ('whole loop', ['--compose', 'all']),
                            ('whole loop, UKF', ['--compose', 'all', '--estimator', 'ukf']),
                            ('fused', ['--compose', 'fused'])):
            quiet = _run(tmp / f'{name}_quiet', seconds, extra)
            print(_row(f'{name}, quiet', quiet), flush=True)
            with CpuHog():
                busy = _run(tmp / f'{name}_hog', seconds, extra)
            print(_row(f'{name}, one core busy', busy), flush=True)
            ratio = busy['tracking_rms'] / quiet['tracking_rms'] if quiet['tracking_rms'] else math.nan
            print(f'{"":32s} tracking RMS one core busy / quiet: {ratio:.2f} (target <= 2)', flush=True)
