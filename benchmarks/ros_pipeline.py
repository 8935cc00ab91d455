"""ROS pipeline: the closed loop as separate processes (motor_sim, rukf_estimator, controller and the
runner's monitor; no recorder), through ``rukf_ros.launch.closed_loop``.

1. Real time: 1 kHz paced on the wall clock with wall-clock stamps (a live graph), 30 s (quick: 5 s):
   achieved sample rate, estimator latency from encoder stamp to estimate publish (p50/p99/max),
   messages lost, late torque commands. Targets: 1 kHz held, zero lost, p99 < 1 ms.
2. As fast as possible on simulated time (lock-step, no sample skipped), 20 s simulated (quick: 3 s):
   real-time factor achieved, RUKF h = 4 and UKF side by side. Target: > 1 with the RUKF.

The runs use a ROS domain of their own (unless ROS_DOMAIN_ID is set) so other graphs on the machine
do not interfere.
"""
import os
import tempfile
from pathlib import Path

os.environ.setdefault('ROS_DOMAIN_ID', str(101 + os.getpid() % 100))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from rukf_ros.launch import closed_loop  # noqa: E402  (after the domain is chosen)


def _loop(output: Path, *args: str) -> dict:
    parsed = closed_loop.build_parser().parse_args(
        ['--no-record', '--quiet', '--output', str(output), *args])
    return closed_loop.run(parsed)


def _lost(summary: dict) -> int:
    return summary['lost_total']


def _cpu(summary: dict) -> str:
    """CPU time (user + system, whole process life) per simulated 1 ms sample, per node."""
    samples = round((summary['duration_sim'] or 0) * 1000)
    cpu = {n: c for n, c in (summary.get('cpu_seconds') or {}).items() if c is not None}
    if not samples or not cpu:
        return 'n/a'
    return ', '.join(f'{n} {c / samples * 1e3:.2f} ms' for n, c in cpu.items())


def run(quick: bool) -> None:
    real_time_seconds = 5.0 if quick else 30.0
    sim_seconds = 3.0 if quick else 20.0
    with tempfile.TemporaryDirectory(prefix='rukf_bench_ros_') as tmp:
        tmp = Path(tmp)
        print(f'### real time: 1 kHz on the wall clock for {real_time_seconds:g} s (RUKF h=4)')
        s = _loop(tmp / 'rt', '--duration', str(real_time_seconds), '--real-time-factor', '1.0',
                  '--clock', 'wall')
        latency = s['estimator_latency'] or {}
        ms = lambda key: latency.get(key, float('nan')) * 1e3  # noqa: E731
        print(f'{"sample rate achieved":34s} {s["sample_rate_achieved"] or 0:10.1f} Hz   (target 1000)')
        print(f'{"estimator latency p50":34s} {ms("p50"):10.3f} ms')
        print(f'{"estimator latency p99":34s} {ms("p99"):10.3f} ms   (target < 1)')
        print(f'{"estimator latency max":34s} {ms("max"):10.3f} ms')
        print(f'{"messages lost":34s} {_lost(s):10d}      (target 0)')
        print(f'{"samples missed by the estimator":34s} {s["samples_missed_by_estimator"] or 0:10d}')
        print(f'{"late torque commands":34s} {s["late_commands"] or 0:10d}')
        print(f'{"tracking RMS":34s} {s["tracking_rms"]:10.5f} rad')
        print(f'{"CPU per sample":34s} {_cpu(s)}')

        print(f'\n### as fast as possible: lock-step on simulated time, {sim_seconds:g} s simulated')
        print(f'{"estimator":12s} {"wall s":>8s} {"real-time factor":>17s} {"lost":>6s} '
              f'{"tracking RMS":>13s}   CPU per sample')
        factors = {}
        for label, extra in (('rukf h=4', ['--estimator', 'rukf', '--horizon', '4']),
                             ('ukf', ['--estimator', 'ukf'])):
            s = _loop(tmp / label.replace(' ', '_').replace('=', ''), '--duration',
                      str(sim_seconds), *extra)
            factors[label] = s['real_time_factor_achieved'] or 0.0
            print(f'{label:12s} {s["wall_time"]:8.1f} {factors[label]:17.2f} {_lost(s):6d} '
                  f'{s["tracking_rms"]:13.5f}   {_cpu(s)}')
        if factors.get('ukf'):
            print(f'ratio rukf/ukf real-time factor: {factors["rukf h=4"] / factors["ukf"]:.2f}'
                  '   (target: rukf > 1.0 on its own)')
