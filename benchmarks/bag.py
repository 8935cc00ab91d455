"""Bag layer: reading, offline replay speed against real time, and the recorder at 1 kHz real time.

* A long run (400 s at 1 kHz; 40 s with --quick) is made by tiling the committed 20 s reference bag in
  time (the encoder and torque streams of a real closed-loop run, shifted by 20 s per tile).
* reading: our reader (batched JointState decoding) against rosbags' reader + generic deserialiser.
* replay: ``rukf-bag replay`` of that run with the RUKF (h = 4) and the UKF, estimates only and with a
  full copy of the inputs; the speed is simulated seconds per wall second (must be >= 10).
* recorder: the closed loop at real time (``rukf-closed-loop --real-time-factor 1``) for 10 s (5 s with
  --quick): messages lost and the recorder's CPU per 1 ms sample, from the runner's summary.
"""
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rukf_ros.bag import metadata as md
from rukf_ros.bag.reader import BagReader
from rukf_ros.bag.types import JOINT_STATE, deserialize
from rukf_ros.bag.writer import BagWriter
from rukf_ros.bag_tools.replay import replay
from rukf_ros.estimation.blas_threads import limit_blas_threads
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig

REFERENCE = Path(__file__).resolve().parents[1] / 'bags' / 'reference_run'
INPUTS = ('/motor/encoder', '/motor/torque_command')


def tiled_run(path: Path, seconds: float) -> int:
    """Write a ``seconds`` long bag of encoder + torque by repeating the reference run; returns samples."""
    reader = BagReader(REFERENCE)
    messages = [(t, lt, bytes(d)) for t, lt, d in reader.messages(INPUTS)]
    span = 20_000_000_000
    tiles = int(np.ceil(seconds / 20.0))
    from rukf_ros.cdr import joint_state as jsc
    decoded = [(t, lt, jsc.decode(d)) for t, lt, d in messages]
    with BagWriter(path) as writer:
        ids = {t: writer.add_topic(t, JOINT_STATE, [md.qos_profile(depth=100)]) for t in INPUTS}
        for tile in range(tiles):
            shift = tile * span
            for topic, log_time, f in decoded:
                if log_time + shift >= seconds * 1e9:
                    continue
                writer.write(ids[topic], log_time + shift,
                             jsc.encode(f.stamp_ns + shift, f.name, f.position, f.velocity, f.effort))
        return writer.message_counts()['/motor/encoder']


def _timed(fn):
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


def bench_reading(bag: Path):
    series, ours = _timed(lambda: BagReader(bag).joint_states(list(INPUTS)))
    count = sum(len(s) for s in series.values())

    def with_rosbags():
        from rosbags.rosbag2 import Reader
        values = []
        with Reader(bag) as reader:
            for connection, _, data in reader.messages():
                values.append(deserialize(data, connection.msgtype).header.stamp.sec)
        return len(values)

    n, theirs = _timed(with_rosbags)
    assert n == count
    print(f'reading {count} JointState messages: ours {ours:.2f} s ({count / ours / 1e3:.0f} k msg/s), '
          f'rosbags reader + deserialize_cdr {theirs:.2f} s ({count / theirs / 1e3:.0f} k msg/s), '
          f'ratio {theirs / ours:.1f}x')


def bench_replay(bag: Path, seconds: float, work: Path):
    """Wall time, and CPU time of this process and of the writer process (what bounds the wall time
    when a second core is free: the shared machine's load moves the wall time a lot)."""
    print(f'replay of {seconds:.0f} s at 1 kHz ({int(seconds * 1000)} samples), load {os.getloadavg()[0]:.1f}:')
    print(f'  {"estimator":<10} {"output":<19} {"bag written":<12} {"wall s":>7} {"x real time":>11} '
          f'{"us/sample":>9} {"CPU s: main":>12} {"writer":>7}')
    walls, cpus = {}, {}
    for estimator, copy, parallel in (('rukf', False, True), ('rukf', True, False), ('rukf', True, True),
                                      ('ukf', False, True)):
        config = FrictionEstimatorConfig(estimator=estimator, horizon=4)
        out = work / f'replay_{estimator}_{copy}_{parallel}'
        children, main = resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime, time.process_time()
        report, wall = _timed(lambda out=out, config=config, copy=copy, parallel=parallel:
                              replay(bag, out, config, copy_inputs=copy, parallel=parallel))
        main = time.process_time() - main
        children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime - children
        shutil.rmtree(out)
        walls[estimator, copy, parallel] = wall
        cpus[estimator, copy, parallel] = max(main, children)
        label = 'RUKF h=4' if estimator == 'rukf' else 'UKF'
        print(f'  {label:<10} {"inputs + estimates" if copy else "estimates":<19} '
              f'{"2nd process" if parallel else "afterwards":<12} {wall:>7.1f} '
              f'{seconds / wall:>11.1f} {wall / len(report.estimates) * 1e6:>9.0f} {main:>12.1f} {children:>7.1f}')
    key_serial, key_parallel = ('rukf', True, False), ('rukf', True, True)
    print(f'  RUKF, inputs + estimates, writer in a 2nd process vs afterwards: wall '
          f'{walls[key_serial] / walls[key_parallel]:.2f}x, busiest process CPU '
          f'{cpus[key_serial] / cpus[key_parallel]:.2f}x (bound with a free core: '
          f'{seconds / cpus[key_parallel]:.1f}x real time; target 10x)')


def bench_recorder(seconds: float, work: Path):
    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get('RUKF_BENCH_DOMAIN_ID', '77'))
    out = work / 'realtime'
    cmd = [sys.executable, '-c', 'import sys; from rukf_ros.runner.closed_loop import main; sys.exit(main())',
           '--duration', str(seconds), '--real-time-factor', '1.0', '--output', str(out), '--quiet']
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    summary_path = out / 'summary.json'
    if not summary_path.exists():
        print(f'recorder at 1 kHz real time: the run failed (exit {done.returncode}): '
              f'{done.stderr.strip().splitlines()[-1:]}')
        return
    summary = json.loads(summary_path.read_text())
    to_recorder = [m for m in summary.get('messages', []) if m.get('subscriber') == 'recorder'
                   and m.get('lost') is not None]   # /diagnostics: listed, not counted
    lost = sum(max(0, m.get('published', 0) - m.get('received', 0)) for m in to_recorder)
    published = sum(m.get('published', 0) for m in to_recorder)
    others = sum(max(0, m.get('published', 0) - m.get('received', 0)) for m in summary.get('messages', [])
                 if m.get('subscriber') != 'recorder')
    counts = {t.name: t.message_count for t in md.load(out / 'bag').topics}
    cpu = summary.get('cpu_seconds', {})
    samples = seconds * 1000.0
    print(f'recorder, closed loop at 1 kHz real time for {seconds:.0f} s '
          f'(achieved real-time factor {summary.get("real_time_factor_achieved", float("nan")):.2f}): '
          f'{published} counted messages published to the recorder, {lost} lost by it '
          f'({others} lost by other subscribers); bag holds {sum(counts.values())} messages')
    if cpu:
        per_sample = ', '.join(f'{node} {value / samples * 1e3:.3f} ms' for node, value in sorted(cpu.items()))
        print(f'  CPU per 1 ms sample (process total incl. start-up): {per_sample}')


def run(quick: bool) -> None:
    limit_blas_threads(1)   # as `rukf-bag` does (OPENBLAS_NUM_THREADS=1)
    seconds = 40.0 if quick else 400.0
    with tempfile.TemporaryDirectory(prefix='rukf_bench_bag_') as tmp:
        work = Path(tmp)
        bag = work / 'long_run'
        samples, made = _timed(lambda: tiled_run(bag, seconds))
        size = sum(p.stat().st_size for p in bag.glob('*.mcap'))
        print(f'writing {2 * samples} JointState messages ({seconds:.0f} s): {made:.1f} s '
              f'({2 * samples / made / 1e3:.0f} k msg/s incl. encoding), {size / 1e6:.1f} MB')
        bench_reading(bag)
        bench_replay(bag, seconds, work)
        bench_recorder(5.0 if quick else 10.0, work)
