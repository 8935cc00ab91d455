"""ROS pipeline: the closed loop as separate processes (motor_sim, rukf_estimator, controller and the
runner's monitor; no recorder), through ``rukf_ros.runner.closed_loop``, plus what one message costs.

1. Per message, in one process: the project's CDR codec (rukf_ros.cdr) against rclpy's
   serialize/deserialize of the same JointState, each 1 kHz encode/decode of the graph on its own, and
   the estimator node's whole path per sample
   (decode, pairing, ``FrictionEstimator.step``, encode, publish without subscribers) against
   ``FrictionEstimator.step`` alone on the same samples: what the node adds to the core. Timed in CPU
   time of this process (best of several rounds), which other jobs on a shared machine inflate far less than wall time.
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


def _per_call_us(fn, n: int, rounds: int = 20) -> float:
    """CPU us per call: the best of ``rounds`` rounds of ``n // rounds`` calls (short rounds, so a few of
    them run undisturbed even on a busy machine)."""
    calls = max(1, n // rounds)
    best = math.inf
    for _ in range(rounds):
        start = time.process_time()
        for _ in range(calls):
            fn()
        best = min(best, (time.process_time() - start) / calls)
    return best * 1e6


def _message_costs(quick: bool) -> None:
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    from rukf_ros.cdr import JointStateWriter
    from rukf_ros.nodes.joint_state import joint_state, read_joint, read_joint_cdr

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
    print(f'{"":34s} {"rukf_ros.cdr":>19s} {"rclpy (typed)":>14s} {"ratio":>7s}')
    print(f'{"build + serialize":34s} {ours_encode:16.2f} us {rclpy_encode:11.2f} us '
          f'{rclpy_encode / ours_encode:6.1f}x')
    print(f'{"deserialize + read the joint":34s} {ours_decode:16.2f} us {rclpy_decode:11.2f} us '
          f'{rclpy_decode / ours_decode:6.1f}x')
    _hot_paths(n)


def _hot_paths(n: int) -> None:
    """Every hand-coded encode/decode the graph does per 1 ms sample, timed on its own."""
    from rukf_ros.bag.reader import series_from_messages
    from rukf_ros.cdr import JointStateWriter, decode_clock, encode_clock
    from rukf_ros.cdr import joint_state as jsc
    from rukf_ros.nodes.joint_state import decode_joint_state, read_joint_cdr

    joint = 'motor_joint'
    encoder = JointStateWriter([joint], (1, 0, 0))
    command = JointStateWriter([joint], (0, 0, 1))
    triple = JointStateWriter([joint], (1, 1, 1))
    friction = JointStateWriter(['alpha0', 'alpha1', 'alpha2', 'alpha0_std', 'alpha1_std', 'alpha2_std'],
                                (6, 0, 0))
    encoder_msg, command_msg = encoder.encode(5, 0.1), command.encode(5, 0.2)
    friction_msg = friction.encode(5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    clock_msg = encode_clock(123_456_789_012)
    rows = [
        ('encoder: encode (motor_sim)', lambda: encoder.encode(123_456_789, 0.1)),
        ('true state: encode (motor_sim)', lambda: triple.encode(123_456_789, 0.1, 0.2, 0.3)),
        ('/clock: encode (motor_sim)', lambda: encode_clock(123_456_789_012)),
        ('/clock: decode (recorder)', lambda: decode_clock(clock_msg)),
        ('friction: encode (estimator)', lambda: friction.encode(123_456_789, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0)),
        ('encoder: read position (estimator)', lambda: read_joint_cdr(encoder_msg, joint, ('position',))),
        ('command: read effort (sim, est.)', lambda: read_joint_cdr(command_msg, joint, ('effort',))),
        ('friction: decode (controller)', lambda: decode_joint_state(friction_msg)),
        ('generic decode (bag tools)', lambda: jsc.decode(friction_msg)),
        ('generic encode (bag tools)', lambda: jsc.encode(123_456_789, [joint], [0.1])),
    ]
    print(f'\n### each hand-coded 1 kHz codec call on its own (CPU time, best of 20 x {n // 20})')
    for label, call in rows:
        print(f'{label:34s} {_per_call_us(call, n):10.2f} us')
    messages = [jsc.encode(k * 1_000_000, [joint, f'{joint}_std'], [0.1, 0.2], [0.3, 0.4], [0.5, 0.6])
                for k in range(100_000)]
    best = math.inf
    for _ in range(3):
        start = time.process_time()
        series_from_messages('/rukf/state_estimate', messages, range(len(messages)))
        best = min(best, time.process_time() - start)
    print(f'{"batch decode, 1e5 estimates (bag)":34s} {best / len(messages) * 1e6:10.2f} us per message')


def _estimator_node_path(quick: bool) -> None:
    """The estimator node's callbacks fed serialized messages directly (no DDS delivery; publishing
    to no subscriber), against the core step alone on the same samples."""
    import rclpy

    from rukf_ros.cdr import JointStateWriter
    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator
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
        start = time.process_time()
        for torque_msg, encoder_msg in inputs:
            node._on_torque(torque_msg)
            node._on_encoder(encoder_msg)
        node_us = (time.process_time() - start) / samples * 1e6
        start = time.process_time()
        for k in range(samples):
            core.step((k + 1) * 1e-3, angles[k + 1], torques[k])
        core_us = (time.process_time() - start) / samples * 1e6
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
