"""The closed loop across two network hosts: motor_sim on host a, estimator + controller + recorder on host b.

The hosts are network namespaces joined by a veth pair (test/netns_hosts.py). Fast DDS runs with the
package's multi-host profile, config/fastdds_udp_nonblocking.xml: UDP only (its shared-memory transport is off,
so every sample crosses the link) and non-blocking sends (without them, every publisher on a link that loses its
carrier blocks in publish() for the outage: the controller could not command zero torque). Discovery is on the
subnet (``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, multicast over the link, plus the other host as a static
peer). The runner (``rukf-closed-loop``) runs on host b and starts motor_sim on host a through its ``--prefix``,
as one would start it through ``ssh`` on a real robot.

- Lock-step: nothing is lost, and the estimates are the same bytes as those of a run on one host (the usual
  shared-memory transport) with the same seed: lock-step makes the closed loop deterministic.
- Real time with a link fault (the veth down for 2.5 s mid-run): nothing crashes, the controller's watchdog
  commands zero torque while the link is down and hands control back after it, the estimator goes on from the
  samples after the gap, the recorder keeps what arrived, and the summary counts the loss per topic.

Skips only where namespaces cannot be made (not root); CI runs the suite as root.
"""
import json
import math
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from netns_hosts import TwoHosts, unavailable_reason
from ros_helpers import CONFIG
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from rukf_ros.nodes import topics

_REASON = unavailable_reason()
pytestmark = pytest.mark.skipif(bool(_REASON), reason=_REASON)

RUNNER = 'import sys; from rukf_ros.runner.closed_loop import main; sys.exit(main())'
LOCK_STEP_SECONDS = 10.0
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _network_env(profile: bool = True) -> dict:
    """Discovery on the subnet; Fast DDS with the multi-host profile (else its defaults, UDP only)."""
    env = dict(os.environ)
    env.update({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'PYTHONUNBUFFERED': '1'})
    env.pop('FASTRTPS_DEFAULT_PROFILES_FILE', None)
    if profile:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(CONFIG / 'fastdds_udp_nonblocking.xml')
    else:
        env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
    return env


def _run_loop(output: Path, args, prefix=(), env=None, timeout=600.0) -> dict:
    """rukf-closed-loop (through ``prefix``) into ``output``; its summary.json."""
    argv = list(prefix) + [sys.executable, '-c', RUNNER, '--output', str(output), '--quiet', *args]
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout)
    summary_file = output / 'summary.json'
    assert summary_file.is_file(), f'no summary (exit {done.returncode}):\n{done.stdout}\n{done.stderr}'
    summary = json.loads(summary_file.read_text())
    summary['_stdout'] = done.stdout
    summary['_returncode'] = done.returncode
    return summary


def _bag_messages(bag: Path, topic: str):
    """(log time ns, raw CDR bytes) of one topic, read with the mcap package (not rukf_ros's reader)."""
    found = []
    for path in sorted(bag.glob('*.mcap')):
        with open(path, 'rb') as stream:
            for _, _, message in make_reader(stream).iter_messages(topics=[topic]):
                found.append((message.log_time, bytes(message.data)))
    return found


def _commands(messages):
    """(log time ns, header stamp ns, effort) of recorded torque commands, decoded with rosbags."""
    decoded = []
    for log_time, data in messages:
        msg = TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState')
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        decoded.append((log_time, stamp, float(msg.effort[0])))
    return decoded


def _stamp(data: bytes) -> int:
    header = TYPESTORE.deserialize_cdr(data, 'sensor_msgs/msg/JointState').header.stamp
    return header.sec * 1_000_000_000 + header.nanosec


def _lost(summary: dict, topic: str, subscriber: str) -> int:
    rows = [m for m in summary['messages'] if m['topic'] == topic and m['subscriber'] == subscriber]
    assert rows, f'no accounting for {topic} at {subscriber}: {summary["messages"]}'
    return rows[0]['lost']


PUBLISHER = """
import sys, time, rclpy
from rclpy.node import Node
from std_msgs.msg import Float64
from rukf_ros.nodes.qos import DATA_QOS
rclpy.init()
node = Node('link_probe_' + sys.argv[1])
if sys.argv[1] == 'sub':
    node.create_subscription(Float64, '/link_probe', lambda msg: None, DATA_QOS)
    end = time.monotonic() + float(sys.argv[2])
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
else:
    pub = node.create_publisher(Float64, '/link_probe', DATA_QOS)
    while pub.get_subscription_count() == 0:
        time.sleep(0.02)
    print('matched', flush=True)
    worst, end = 0.0, time.monotonic() + float(sys.argv[2])
    while time.monotonic() < end:
        started = time.monotonic()
        pub.publish(Float64(data=started))
        worst = max(worst, time.monotonic() - started)
        time.sleep(0.001)
    print('worst', worst, flush=True)
"""


def _worst_publish_during_outage(hosts, env) -> float:
    """Longest publish() call of a 1 kHz publisher on host b while host a's subscriber is cut off for 2 s."""
    sub = subprocess.Popen(hosts.prefix('a') + [sys.executable, '-c', PUBLISHER, 'sub', '40'], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pub = subprocess.Popen(hosts.prefix('b') + [sys.executable, '-c', PUBLISHER, 'pub', '6'], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert pub.stdout.readline().strip() == 'matched'
        time.sleep(1.5)
        hosts.set_link(up=False)
        time.sleep(2.0)
        hosts.set_link(up=True)
        out, _ = pub.communicate(timeout=60)
    finally:
        for process in (pub, sub):
            process.kill()
            process.wait()
    return float(out.split()[-1])


def test_multi_host_profile_keeps_publishers_from_blocking_on_a_dead_link(hosts):
    plain = _worst_publish_during_outage(hosts, _network_env(profile=False))
    with_profile = _worst_publish_during_outage(hosts, _network_env())
    print(f'\nlongest publish() during a 2 s outage: {plain:.3f} s with Fast DDS defaults, '
          f'{with_profile:.3f} s with config/fastdds_udp_nonblocking.xml')
    assert plain > 0.5           # Fast DDS's default UDP transport: the sending thread hangs for the outage
    assert with_profile < 0.25   # the profile's non-blocking sends (a loaded machine may add scheduling delay)


@pytest.fixture
def hosts():
    with TwoHosts() as made:
        yield made
    assert not made.exists(), 'namespaces left behind'


def test_lock_step_across_the_link_equals_one_host_bit_for_bit(tmp_path, hosts):
    args = ['--duration', str(LOCK_STEP_SECONDS)]
    before = hosts.link_bytes('b')
    split = _run_loop(tmp_path / 'two_hosts', args + ['--prefix', 'motor_sim=' + ' '.join(hosts.prefix('a'))],
                      prefix=hosts.prefix('b'), env=_network_env())
    after = hosts.link_bytes('b')
    single = _run_loop(tmp_path / 'one_host', args)

    for summary in (split, single):
        assert summary['exit_codes'] and all(code == 0 for code in summary['exit_codes'].values()), summary
        assert summary['lost_total'] == 0, summary['messages']
        assert summary['duration_sim'] == pytest.approx(LOCK_STEP_SECONDS, abs=2e-3)
    samples = round(LOCK_STEP_SECONDS * 1000)
    # Every encoder and true-state sample left host a over the veth (each is a JointState of > 60 bytes),
    # and every torque command came back over it.
    assert after['rx'] - before['rx'] > 2 * samples * 60
    assert after['tx'] - before['tx'] > samples * 60

    for topic in (topics.STATE_ESTIMATE, topics.FRICTION_PARAMETERS, topics.TORQUE_COMMAND):
        two = [data for _, data in _bag_messages(Path(split['recording']), topic)]
        one = [data for _, data in _bag_messages(Path(single['recording']), topic)]
        assert len(two) == len(one) >= samples - 1, topic
        differing = sum(a != b for a, b in zip(two, one))
        assert differing == 0, f'{topic}: {differing} of {len(one)} messages differ between the runs'
    print(f'\ntwo hosts, lock-step {LOCK_STEP_SECONDS:g} s: {samples} samples, 0 lost, '
          f'{after["rx"] - before["rx"]} B in / {after["tx"] - before["tx"]} B out over the veth; '
          f'wall {split["wall_time"]:.1f} s (one host {single["wall_time"]:.1f} s); estimates identical')


def test_link_fault_in_real_time(tmp_path, hosts):
    duration, outage = 15.0, 2.5   # long enough for a late start, the cut and control handed back
    # 250 Hz and watchdog stages of 0.3 s / 0.8 s: the graph must keep up in real time for control to be handed
    # back, and a loaded 2-core machine may lag a 1 kHz graph by more than the default 0.05 s / 0.2 s. The
    # outage is far longer than either stage, so the watchdog must act while the link is down. The limits on the
    # age of estimates and commands (by stamp) are widened alike, to the first stage.
    loaded_machine_settings = ['--set', 'motor_sim.sample_rate=250.0', '--set', 'rukf_estimator.dt=0.004',
                               '--set', 'controller.stale_timeout=0.3', '--set', 'controller.zero_torque_timeout=0.8',
                               '--set', 'controller.max_estimate_age=0.3',
                               '--set', 'rukf_estimator.max_publish_age=0.3', '--set', 'motor_sim.max_command_age=0.3']
    marks = {}

    def cut_the_link():
        # Wait until the loop runs over the link -- samples a -> b and torque commands b -> a (about 150 B each
        # at 250 Hz; acknowledgements add little) -- let it run, then 2.5 s without a link. Samples alone are not
        # enough: beside two CPU hogs the controller once matched the estimator's publisher only after the cut,
        # had never had an estimate, so its watchdog had nothing to time out and the outage saw no command.
        start = hosts.link_bytes('b')
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            now = hosts.link_bytes('b')
            if now['rx'] - start['rx'] >= 100_000 and now['tx'] - start['tx'] >= 50_000:
                break
            time.sleep(0.05)
        time.sleep(2.0)
        marks['down'] = time.time_ns()
        hosts.set_link(up=False)
        time.sleep(outage)
        hosts.set_link(up=True)
        marks['up'] = time.time_ns()

    fault = threading.Thread(target=cut_the_link, daemon=True)
    fault.start()
    summary = _run_loop(tmp_path / 'fault', ['--duration', str(duration), '--real-time-factor', '1.0',
                                             '--clock', 'wall', '--drain', '5.0', *loaded_machine_settings,
                                             '--prefix', 'motor_sim=' + ' '.join(hosts.prefix('a'))],
                        prefix=hosts.prefix('b'), env=_network_env())
    fault.join(timeout=30.0)
    assert 'down' in marks and 'up' in marks, 'the link was never cut: no samples crossed it'

    # Nothing crashed: every node stopped cleanly with its stats line.
    assert all(code == 0 for code in summary['exit_codes'].values()), summary['exit_codes']
    assert not summary['missing_stats'], summary['missing_stats']
    # Loss is accounted per topic and subscriber (RELIABLE writers keep 10000 samples, so after a short
    # outage at 250 Hz they repair what the link dropped: the count may well be 0).
    for row in summary['messages']:
        if row['topic'] != topics.DIAGNOSTICS:   # listed, not counted (runner.summary.NOT_COUNTED)
            assert row['lost'] == max(0, row['published'] - row['received']), row
    lost_encoder = _lost(summary, topics.ENCODER, 'rukf_estimator')

    bag = Path(summary['recording'])
    commands = _commands(_bag_messages(bag, topics.TORQUE_COMMAND))
    down, up = marks['down'], marks['up']
    # What the controller published (the recorder on its host logged) while the link was down, from
    # zero_torque_timeout (0.8 s) after the last estimate on, must be zero torque: its watchdog's commands, or
    # answers to estimates of samples older than that.
    during = [u for logged, _, u in commands if down + 1.1e9 < logged < up]
    after = [u for _, stamp, u in commands if stamp > up + 1.0e9]
    assert len(during) > 10, 'the watchdog did not command zero torque while the link was down'
    assert all(u == 0.0 for u in during), f'non-zero torque while the estimates were cut off: {during[:5]}'
    assert after and any(u != 0.0 for u in after), 'control was not handed back after the link came up'

    estimates = _bag_messages(bag, topics.STATE_ESTIMATE)
    resumed = [data for _, data in estimates if _stamp(data) > up + 0.5e9]
    assert resumed, 'no estimate after the link came back'
    last = TYPESTORE.deserialize_cdr(resumed[-1], 'sensor_msgs/msg/JointState')
    assert all(math.isfinite(v) for v in list(last.position) + list(last.velocity) + list(last.effort))

    # The recorder kept what arrived, and the bag opens in rosbags and in mcap.
    recorder_rows = {m['topic']: m['received'] for m in summary['messages'] if m['subscriber'] == 'recorder'}
    with AnyReader([bag]) as reader:
        in_bag = {c.topic: c.msgcount for c in reader.connections}
    for topic, received in recorder_rows.items():
        assert in_bag.get(topic, 0) == received, (topic, in_bag.get(topic), received)
    print(f'\nlink fault: encoder samples lost {lost_encoder}, zero-torque commands during the outage '
          f'{len(during)}, wall {summary["wall_time"]:.1f} s')
