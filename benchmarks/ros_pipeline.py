"""ROS pipeline: the closed loop as separate processes (motor_sim, rukf_estimator, controller and the
runner's monitor; no recorder), through ``rukf_ros.runner.closed_loop``, plus what one message costs.

1. Per message, in one process: the nodes' own CDR codec (rukf_ros.nodes.cdr) against rclpy's
   serialize/deserialize of the same JointState, and the estimator node's whole path per sample
   (decode, pairing, ``FrictionEstimator.step``, encode, publish without subscribers) against
   ``FrictionEstimator.step`` alone on the same samples: what the node adds to the core.
2. Real time: 1 kHz paced on the wall clock with wall-clock stamps (a live graph), 30 s (quick: 5 s):
   achieved sample rate, estimator latency from encoder stamp to estimate publish (p50/p99/max),
   messages lost, late torque commands. Targets: 1 kHz held, zero lost, p99 < 1 ms.
3. As fast as possible on simulated time (lock-step, no sample skipped), 20 s simulated (quick: 3 s):
   real-time factor achieved, RUKF h = 4 and UKF side by side. Target: > 1 with the RUKF.

Runs 2 and 3 are repeated (3 times, quick: once) and the median is printed with the spread, with the
load average of the machine before each run (other jobs share its 2 cores). CPU per sample is user +
system time over each process's life (start-up imports included, ~1-2 s of it) over the samples.

The runs use a ROS domain of their own (unless ROS_DOMAIN_ID is set) so other graphs on the machine
do not interfere.
"""
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault('ROS_DOMAIN_ID', str(101 + os.getpid() % 100))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from rukf_ros.runner import closed_loop  # noqa: E402  (after the domain is chosen)


def _loop(output: Path, *args: str) -> dict:
    parsed = closed_loop.build_parser().parse_args(
        ['--no-record', '--quiet', '--output', str(output), *args])
    load = os.getloadavg()[0]
    summary = closed_loop.run(parsed)
    summary['load_before'] = load
    return summary


def _cpu_per_sample(summary: dict) -> dict:
    """CPU ms (user + system, whole process life) per simulated 1 ms sample, per node."""
    samples = round((summary['duration_sim'] or 0) * 1000)
    return {n: c / samples * 1e3 for n, c in (summary.get('cpu_seconds') or {}).items()
            if c is not None and samples}


def _median(values):
    values = [v for v in values if v is not None and math.isfinite(v)]
    return statistics.median(values) if values else math.nan


def _spread(values, fmt='{:.2f}'):
    values = [v for v in values if v is not None and math.isfinite(v)]
    if len(values) < 2:
        return ''
    return f'  [{fmt.format(min(values))} .. {fmt.format(max(values))}]'


def _cpu_line(runs) -> str:
    per_node = {}
    for s in runs:
        for node, ms in _cpu_per_sample(s).items():
            per_node.setdefault(node, []).append(ms)
    return ', '.join(f'{n} {_median(v):.2f} ms' for n, v in per_node.items()) or 'n/a'


def _per_call_us(fn, n: int) -> float:
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - start) / n)
    return best * 1e6


def _message_costs(quick: bool) -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    from rukf_ros.nodes.cdr import JointStateWriter, read_joint_cdr
    from rukf_ros.nodes.joint_state import joint_state, read_joint

    n = 2000 if quick else 20000
    names = ['motor_joint', 'motor_joint_std']
    values = (0.1, 1e-4, 2.0, 1e-2, 0.3, 1e-3)
    writer = JointStateWriter(names, (2, 2, 2))
    data = writer.encode(1_000_000, *values)
    ours_encode = _per_call_us(lambda: writer.encode(1_000_000, *values), n)
    rclpy_encode = _per_call_us(lambda: serialize_message(joint_state(
        1_000_000, names, values[0:2], values[2:4], values[4:6])), n)
    ours_decode = _per_call_us(lambda: read_joint_cdr(data, 'motor_joint', ('position', 'velocity')), n)
    rclpy_decode = _per_call_us(lambda: read_joint(deserialize_message(data, JointState), 'motor_joint',
                                                   ('position', 'velocity')), n)
    print('### one state-estimate JointState, in one process')
    print(f'{"":34s} {"rukf_ros.nodes.cdr":>19s} {"rclpy (typed)":>14s} {"ratio":>7s}')
    print(f'{"build + serialize":34s} {ours_encode:16.2f} us {rclpy_encode:11.2f} us '
          f'{rclpy_encode / ours_encode:6.1f}x')
    print(f'{"deserialize + read the joint":34s} {ours_decode:16.2f} us {rclpy_decode:11.2f} us '
          f'{rclpy_decode / ours_decode:6.1f}x')


def _estimator_node_path(quick: bool) -> None:
    """The estimator node's callbacks fed serialized messages directly (no DDS delivery; publishing
    to no subscriber), against the core step alone on the same samples."""
    import rclpy

    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator
    from rukf_ros.nodes.cdr import JointStateWriter
    from rukf_ros.nodes.rukf_estimator import EstimatorNode

    samples = 1000 if quick else 4000
    dt_ns = 1_000_000
    torques = [0.5 * math.sin(2 * math.pi * k * 1e-3) for k in range(samples + 1)]
    angles = [0.1 * math.sin(2 * math.pi * k * 1e-3) for k in range(samples + 1)]
    encoder = JointStateWriter(['motor_joint'], (1, 0, 0))
    command = JointStateWriter(['motor_joint'], (0, 0, 1))
    inputs = [(command.encode(k * dt_ns, torques[k]), encoder.encode((k + 1) * dt_ns, angles[k + 1]))
              for k in range(samples)]
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    try:
        # Its own node name: nothing in this domain subscribes, so the publishes go nowhere.
        node = EstimatorNode(context=context, cli_args=['--ros-args', '-r',
                                                        '__node:=bench_rukf_estimator'])
        core = FrictionEstimator(node.config)
        node._on_encoder(encoder.encode(0, angles[0]))
        core.step(0.0, angles[0], 0.0)
        start = time.perf_counter()
        for torque_msg, encoder_msg in inputs:
            node._on_torque(torque_msg)
            node._on_encoder(encoder_msg)
        node_us = (time.perf_counter() - start) / samples * 1e6
        start = time.perf_counter()
        for k in range(samples):
            core.step((k + 1) * 1e-3, angles[k + 1], torques[k])
        core_us = (time.perf_counter() - start) / samples * 1e6
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    print(f'\n### estimator node path per sample ({node.config.estimator}, in one process, no DDS)')
    print(f'{"node callbacks (decode .. publish)":34s} {node_us:10.1f} us')
    print(f'{"FrictionEstimator.step alone":34s} {core_us:10.1f} us')
    print(f'{"node overhead":34s} {node_us - core_us:10.1f} us   (node / core {node_us / core_us:.2f})')


def run(quick: bool) -> None:
    real_time_seconds = 5.0 if quick else 30.0
    sim_seconds = 3.0 if quick else 20.0
    repeats = 1 if quick else 3
    _message_costs(quick)
    _estimator_node_path(quick)
    with tempfile.TemporaryDirectory(prefix='rukf_bench_ros_') as tmp:
        tmp = Path(tmp)
        print(f'\n### real time: 1 kHz on the wall clock for {real_time_seconds:g} s (RUKF h=4), '
              f'median of {repeats}')
        runs = [_loop(tmp / f'rt{i}', '--duration', str(real_time_seconds), '--real-time-factor',
                      '1.0', '--clock', 'wall') for i in range(repeats)]

        def figure(label, values, unit, target='', fmt='{:.3f}'):
            print(f'{label:34s} {fmt.format(_median(values)):>10s} {unit:3s}{target}'
                  f'{_spread(values, fmt)}')

        latency = [(s['estimator_latency'] or {}) for s in runs]
        figure('sample rate achieved', [s['sample_rate_achieved'] for s in runs], 'Hz',
               '  (target 1000)', '{:.1f}')
        for key, target in (('p50', ''), ('p99', '  (target < 1)'), ('max', '')):
            figure(f'estimator latency {key}', [lat.get(key, math.nan) * 1e3 for lat in latency],
                   'ms', target)
        figure('messages lost', [s['lost_total'] for s in runs], '', '  (target 0)', '{:.0f}')
        figure('samples missed by the estimator',
               [s['samples_missed_by_estimator'] or 0 for s in runs], '', '', '{:.0f}')
        figure('late torque commands', [s['late_commands'] or 0 for s in runs], '', '', '{:.0f}')
        figure('tracking RMS', [s['tracking_rms'] for s in runs], 'rad', '', '{:.5f}')
        print(f'{"CPU per sample (median)":34s} {_cpu_line(runs)}')
        loads = ', '.join(f'{s["load_before"]:.1f}' for s in runs)
        print(f'{"load average before each run":34s} {loads}')

        print(f'\n### as fast as possible: lock-step on simulated time, {sim_seconds:g} s simulated, '
              f'median of {repeats}')
        print(f'{"estimator":12s} {"wall s":>8s} {"real-time factor":>17s} {"lost":>6s} '
              f'{"tracking RMS":>13s}   CPU per sample')
        factors = {}
        for label, extra in (('rukf h=4', ['--estimator', 'rukf', '--horizon', '4']),
                             ('ukf', ['--estimator', 'ukf'])):
            runs = [_loop(tmp / f'{label.replace(" ", "_").replace("=", "")}_{i}', '--duration',
                          str(sim_seconds), *extra) for i in range(repeats)]
            rtf = [s['real_time_factor_achieved'] or 0.0 for s in runs]
            factors[label] = _median(rtf)
            print(f'{label:12s} {_median([s["wall_time"] for s in runs]):8.1f} '
                  f'{factors[label]:17.2f} {_median([s["lost_total"] for s in runs]):6.0f} '
                  f'{_median([s["tracking_rms"] for s in runs]):13.5f}   {_cpu_line(runs)}'
                  f'{_spread(rtf)}')
        if factors.get('ukf'):
            print(f'ratio rukf/ukf real-time factor: {factors["rukf h=4"] / factors["ukf"]:.2f}'
                  '   (target: rukf > 1.0 on its own)')
