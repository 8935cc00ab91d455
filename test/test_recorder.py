"""The recorder node as a real process: zero loss at 1 kHz, the publishers' QoS and type hashes in the
bag, clean close on SIGINT/SIGTERM, at most the unflushed chunk lost on SIGKILL, bad parameters."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader

from rukf_ros.bag import metadata as md
from rukf_ros.bag.errors import BagError
from rukf_ros.bag.mcap_scan import McapScanner
from rukf_ros.bag.reader import BagReader
from rukf_ros.bag.recover import recover

RATE = 1000.0
TOPICS = ['/motor/encoder', '/motor/true_state', '/clock', '/lossy']


def start_recorder(bag, *params):
    args = [sys.executable, '-c', 'import sys; from rukf_ros.nodes.recorder import main; sys.exit(main())',
            '--ros-args', '-p', f'output:={bag}', '-p', f'topics:=[{",".join(TOPICS)}]', *params]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stats_of(stdout: str) -> dict:
    lines = [line for line in stdout.splitlines() if line.startswith('RUKF_STATS ')]
    assert lines, stdout
    return json.loads(lines[-1][len('RUKF_STATS '):])


class Publishers:
    """Encoder and true state (reliable, depth 100), /clock (reliable, depth 10), /lossy (best effort)."""

    def __init__(self):
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        self.rclpy = rclpy
        self.JointState, self.Clock = JointState, Clock
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('recorder_test_publisher', context=self.context)
        data = QoSProfile(depth=100)
        self.pubs = {'/motor/encoder': self.node.create_publisher(JointState, '/motor/encoder', data),
                     '/motor/true_state': self.node.create_publisher(JointState, '/motor/true_state', data),
                     '/clock': self.node.create_publisher(Clock, '/clock', QoSProfile(depth=10)),
                     '/lossy': self.node.create_publisher(
                         JointState, '/lossy', QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))}

    def wait_for_recorder(self, timeout=30.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() >= 1 for p in self.pubs.values()):
                time.sleep(0.3)   # let the endpoints finish matching
                return
            time.sleep(0.05)
        raise AssertionError('the recorder did not subscribe to every topic')

    def run(self, samples, start=0, recorded=None):
        """Publish ``samples`` samples at 1 kHz wall time; sample k is stamped k ms.

        With ``recorded`` (the count of samples in the recorder's bag on disk) it is lock-step with the
        recorder where a starved machine would otherwise overflow the recorder's queues (queue_depth 1000):
        at most MAX_AHEAD samples go out that are not yet in the bag. On a quiet machine it never waits.
        """
        t0 = time.perf_counter()
        in_bag = 0
        for k in range(start, start + samples):
            if recorded is not None and k - in_bag > MAX_AHEAD:
                deadline = time.monotonic() + 120.0     # a liveness bound only
                while (in_bag := recorded()) < k - MAX_AHEAD:
                    assert time.monotonic() < deadline, f'the recorder did not write sample {k - MAX_AHEAD}'
                    time.sleep(0.02)
            sec, nsec = divmod(k * 1_000_000, 1_000_000_000)
            clock = self.Clock()
            clock.clock.sec, clock.clock.nanosec = sec, nsec
            self.pubs['/clock'].publish(clock)
            for topic in ('/motor/encoder', '/motor/true_state', '/lossy'):
                msg = self.JointState(name=['motor_joint'], position=[k * 1e-3])
                msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
                self.pubs[topic].publish(msg)
            target = t0 + (k - start + 1) / RATE
            while time.perf_counter() < target:
                pass

    def flush(self):
        from rclpy.duration import Duration
        for pub in self.pubs.values():
            pub.wait_for_all_acked(Duration(seconds=5.0))

    def advertised_hash(self, topic):
        (info,) = self.node.get_publishers_info_by_topic(topic)
        return f'RIHS01_{info.topic_type_hash.value.hex()}'

    def close(self):
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


MAX_AHEAD = 800      # samples published but not yet in the bag: below the recorder's queue_depth of 1000
RELIABLE = ['/motor/encoder', '/motor/true_state', '/clock']


def wait_until(predicate, what, timeout=120.0):
    """Polls ``predicate()`` until it holds (the timeout is a liveness bound only)."""
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.02)


def samples_in_bag(bag):
    """Samples of every reliable topic in the chunks the recorder has written out so far (its file is still
    open: a chunk being written is skipped)."""
    counts = dict.fromkeys(RELIABLE, 0)
    for path in bag.glob('*.mcap'):
        try:
            for channel, _, _, _ in McapScanner(path, strict=False).messages():
                if channel.topic in counts:
                    counts[channel.topic] += 1
        except BagError:     # not even a header yet
            pass
    return min(counts.values())


@pytest.fixture
def publishers():
    pubs = Publishers()
    yield pubs
    pubs.close()


@pytest.mark.parametrize('stop, sim_time', [(signal.SIGINT, False), (signal.SIGTERM, True)])
def test_recording_at_1khz_loses_nothing_and_closes_cleanly(tmp_path, publishers, stop, sim_time):
    bag = tmp_path / 'run'
    proc = start_recorder(bag, '-p', f'use_sim_time:={"true" if sim_time else "false"}')
    try:
        publishers.wait_for_recorder()
        samples = 2000
        publishers.run(samples, recorded=lambda: samples_in_bag(bag))
        publishers.flush()
        # Stopped once every sample is in the bag (the recorder's acknowledgement; on a starved machine its
        # drain_time on shutdown may not suffice to take a backlog, and what it did not take it did not lose).
        wait_until(lambda: samples_in_bag(bag) == samples, 'every sample in the bag')
        proc.send_signal(stop)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    stats = stats_of(out)
    for topic in RELIABLE:
        assert stats['received'][topic] == samples, stats
    # best effort may drop in principle; on one machine at 1 kHz it does not, and it must not exceed
    assert stats['received']['/lossy'] <= samples

    meta = md.load(bag)
    counts = {t.name: t.message_count for t in meta.topics}
    assert counts == stats['received']
    assert md.validate(yaml.safe_load((bag / 'metadata.yaml').read_text())) == []
    qos = {t.name: t.offered_qos_profiles[0] for t in meta.topics}
    assert qos['/lossy']['reliability'] == 'best_effort'
    assert qos['/motor/encoder']['reliability'] == 'reliable'
    for t in meta.topics:
        assert t.type_description_hash == publishers.advertised_hash(t.name)

    with RosbagsReader(bag) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        assert sum(1 for _ in reader.messages()) == sum(counts.values())
    (mcap_file,) = bag.glob('*.mcap')
    with open(mcap_file, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_summary() is not None   # closed cleanly: summary section present
        decoded = sum(1 for _ in reader.iter_decoded_messages())
    assert decoded == sum(counts.values())

    encoder = BagReader(bag).joint_states(['/motor/encoder'])['/motor/encoder']
    np.testing.assert_array_equal(encoder.stamp_ns, np.arange(samples) * 1_000_000)
    assert np.all(np.diff(encoder.log_time_ns) >= 0)
    if sim_time:
        # receive time on the simulated clock: sample k arrives when /clock says about k ms
        lag = encoder.log_time_ns - encoder.stamp_ns
        assert np.all(np.abs(lag) <= 20_000_000) and np.median(np.abs(lag)) <= 1_000_000


def test_sigkill_loses_at_most_the_unflushed_chunk(tmp_path, publishers):
    bag = tmp_path / 'killed'
    proc = start_recorder(bag, '-p', 'flush_interval:=0.2')
    try:
        publishers.wait_for_recorder()
        publishers.run(1500)
        publishers.flush()
        time.sleep(0.6)   # > flush_interval + batch period: everything received is flushed
        publishers.run(300, start=1500)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    report = recover(bag)
    kept = report.topics['/motor/encoder']
    assert 1500 <= kept <= 1800
    encoder = BagReader(bag).joint_states(['/motor/encoder'])['/motor/encoder']
    np.testing.assert_array_equal(encoder.stamp_ns, np.arange(kept) * 1_000_000)
    with RosbagsReader(bag) as reader:
        assert sum(1 for _ in reader.messages()) == sum(report.topics.values())


@pytest.mark.parametrize('params, words', [
    (['-p', 'compression:=gzip'], "'compression'"),
    (['-p', 'flush_interval:=0.0'], "'flush_interval'"),
    (['-p', 'topics:=[motor/encoder]'], "'topics'"),
])
def test_bad_parameters_end_the_recorder_with_one_line(tmp_path, params, words):
    proc = start_recorder(tmp_path / 'bag', *params)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert words in err and 'Traceback' not in err
    assert len([line for line in err.splitlines() if line.strip()]) == 1, err


def test_an_existing_output_is_refused(tmp_path):
    (tmp_path / 'bag').mkdir()
    (tmp_path / 'bag' / 'keep.txt').write_text('mine')
    proc = start_recorder(tmp_path / 'bag')
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "'output'" in err and 'exists already' in err
    assert os.listdir(tmp_path / 'bag') == ['keep.txt']
