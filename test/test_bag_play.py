"""rukf-bag play: what goes out (topics, order, remaps, /clock from the bag's times, loops), and
lock-step play into a live rukf_estimator on sim time reproducing the recorded estimates."""
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from rukf_ros.bag.reader import BagReader
from rukf_ros.bag.synthetic import write_run
from rukf_ros.bag_tools.play import PlaySettings, live_differences, lock_step_order, parse_remaps, play
from rukf_ros.bag_tools.replay import replay
from rukf_ros.cdr import joint_state as jsc


class _SpinningNode:
    """A test node of its own context, spun by a thread of its own until :meth:`close`."""

    def _start_spinning(self):
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self.running:
            self.executor.spin_once(timeout_sec=0.02)

    def close(self):
        self.running = False
        self.thread.join(timeout=5)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


class Listener(_SpinningNode):
    """Collects what the player sends, in a thread of its own."""

    def __init__(self, topics):
        import rclpy
        from rclpy.qos import QoSProfile
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('play_listener', context=self.context)
        self.got = {t: [] for t in topics}
        for topic in topics:
            cls = Clock if topic == '/clock' else JointState
            self.node.create_subscription(cls, topic, lambda m, t=topic: self.got[t].append(m),
                                          QoSProfile(depth=1000))
        self._start_spinning()



def test_remaps_parse_and_reject_bad_forms():
    assert parse_remaps(['/a:=/b', '/c:=/d/e']) == {'/a': '/b', '/c': '/d/e'}
    for bad in ('/a=/b', 'a:=/b', '/a:=b'):
        with pytest.raises(ValueError):
            parse_remaps([bad])
    with pytest.raises(ValueError, match='rate'):
        PlaySettings(rate=0.0)


def test_lock_step_order_restores_the_closed_loops_order():
    def enc(k):
        return ('/motor/encoder', k * 10, jsc.encode(k * 1000, ['motor_joint'], [0.0]))

    def cmd(k):
        return ('/motor/torque_command', k * 10 + 5, jsc.encode(k * 1000, ['motor_joint'], effort=[1.0]))

    def ref(k):
        return ('/controller/reference', k * 10 + 6, jsc.encode(k * 1000, ['motor_joint'], [0.0]))

    # as recorded: command 1 after samples 2 and 3; commands 4..6 ahead of their samples; no command 3
    recorded = [enc(0), cmd(0), enc(1), ref(1), enc(2), enc(3), cmd(1), cmd(2), cmd(4), cmd(5), cmd(6),
                enc(4), enc(5), enc(6)]
    order = [(t.split('/')[-1][:3], jsc.decode(d).stamp_ns // 1000)
             for t, _, d in lock_step_order(iter(recorded), PlaySettings(lock_step=True),
                                            commanded={1000 * k for k in (0, 1, 2, 4, 5, 6)},
                                            sampled={1000 * k for k in range(7)})]
    assert order == [('enc', 0), ('tor', 0), ('enc', 1), ('ref', 1), ('tor', 1), ('enc', 2), ('tor', 2),
                     ('enc', 3), ('enc', 4), ('tor', 4), ('enc', 5), ('tor', 5), ('enc', 6), ('tor', 6)]


def test_play_sends_the_selected_topics_in_order_with_the_bags_clock(tmp_path):
    write_run(tmp_path / 'bag', samples=150)
    listener = Listener(['/replayed/encoder', '/motor/torque_command', '/clock', '/rukf/state_estimate'])
    try:
        settings = PlaySettings(rate=3.0, topics=['/motor/encoder', '/motor/torque_command'],
                                remap={'/motor/encoder': '/replayed/encoder'}, start_delay=1.5,
                                loop=True, passes=2)
        result = play(tmp_path / 'bag', settings)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and len(listener.got['/replayed/encoder']) < 300:
            time.sleep(0.05)
    finally:
        listener.close()
    assert result.loops == 2
    assert dict(result.published) == {'/motor/encoder': 300, '/motor/torque_command': 300}
    assert listener.got['/rukf/state_estimate'] == []            # not selected
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in listener.got['/replayed/encoder']]
    expected = list(np.arange(150) * 1_000_000)
    assert stamps == expected * 2                                  # in order, twice
    np.testing.assert_allclose([m.position[0] for m in listener.got['/replayed/encoder'][:150]],
                               0.5 * np.sin(2 * np.pi * np.arange(150) * 1e-3), atol=1e-12)
    # /clock carries the bag's log times: the encoder's (k ms) and the command's (k ms + 2 ns)
    clock = [m.clock.sec * 10**9 + m.clock.nanosec for m in listener.got['/clock']]
    reader_times = sorted({lt for _, lt, _ in BagReader(tmp_path / 'bag').messages(
        ['/motor/encoder', '/motor/torque_command'])})
    assert clock[:len(reader_times)] == reader_times
    assert result.clock_published == 2 * len(reader_times)


@pytest.fixture
def estimator_process(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, '-c', 'import sys; from rukf_ros.nodes.rukf_estimator import main; sys.exit(main())',
         '--ros-args', '-p', 'use_sim_time:=true'], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    yield proc
    if proc.poll() is None:
        proc.send_signal(2)
        try:
            proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


def test_lock_step_play_into_a_live_estimator_reproduces_the_recorded_estimates(tmp_path, estimator_process):
    # A run whose "recorded" estimates come from the offline estimator with the node's defaults.
    write_run(tmp_path / 'inputs', samples=400, with_estimates=False)
    replay(tmp_path / 'inputs', tmp_path / 'recorded')
    settings = PlaySettings(lock_step=True, start_delay=30.0, lock_step_timeout=5.0)
    result = play(tmp_path / 'recorded', settings)
    assert result.lock_step_timeouts == 0
    assert result.published['/motor/encoder'] == 400
    assert '/rukf/state_estimate' not in result.published    # the estimator's outputs are not replayed
    differences = live_differences(BagReader(tmp_path / 'recorded'), result, settings)
    assert {d.quantity for d in differences} == {'theta', 'omega', 'friction_torque', 'alpha0', 'alpha1',
                                                 'alpha2'}
    for d in differences:
        assert d.matched == 400, d
        assert d.max_abs <= 1e-9 * max(1.0, d.recorded_rms), d
    live = [jsc.decode(data).stamp_ns for _, data in result.live['/rukf/state_estimate']]
    assert live == list(np.arange(400) * 1_000_000)


def test_lock_step_with_no_estimator_listening_is_an_error(tmp_path):
    write_run(tmp_path / 'bag', samples=20)
    from rukf_ros.bag.errors import BagError
    settings = PlaySettings(lock_step=True, start_delay=0.3, remap={'/motor/encoder': '/nobody/encoder'})
    with pytest.raises(BagError, match='lock-step: nothing subscribes to /nobody/encoder'):
        play(tmp_path / 'bag', settings)


class SilentEstimator(_SpinningNode):
    """Listens on the encoder topic and offers an estimate topic, but never answers."""

    def __init__(self):
        import rclpy
        from sensor_msgs.msg import JointState

        from rukf_ros.nodes.qos import DATA_QOS
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node('silent_estimator', context=self.context)
        self.samples = 0
        self.node.create_subscription(JointState, '/motor/encoder', self._count, DATA_QOS)
        self.node.create_publisher(JointState, '/rukf/state_estimate', DATA_QOS)
        self._start_spinning()

    def _count(self, message):
        self.samples += 1



def test_lock_step_ends_after_ten_unanswered_samples_in_a_row(tmp_path):
    # Starvation only makes answers later, never earlier: with an estimator that never answers the run
    # must end at the tenth sample, whatever the load.
    write_run(tmp_path / 'bag', samples=50, with_estimates=False)
    from rukf_ros.bag.errors import BagError
    silent = SilentEstimator()
    try:
        settings = PlaySettings(lock_step=True, start_delay=30.0, lock_step_timeout=0.05, lock_step_settle=0.0)
        with pytest.raises(BagError, match='lock-step: 10 samples in a row got no estimate on /rukf/state_estimate'):
            play(tmp_path / 'bag', settings)
    finally:
        silent.close()
