"""Node processes: SIGINT and SIGTERM end each node cleanly (exit code 0, its RUKF_STATS line), and an
interrupted closed-loop runner stops its nodes in order and still reports."""
import signal
import subprocess
import sys
import time

import pytest
from ros_helpers import TIMEOUT, Probe, start_node
from sensor_msgs.msg import JointState

from rukf_ros.nodes import topics
from rukf_ros.runner.processes import child_environment


@pytest.mark.parametrize('module, sig, topic', [
    ('motor_sim', signal.SIGTERM, topics.ENCODER),
    ('rukf_estimator', signal.SIGINT, topics.STATE_ESTIMATE),
    ('controller', signal.SIGTERM, topics.TORQUE_COMMAND),
])
def test_signal_ends_the_node_cleanly_with_its_stats_line(tmp_path, ros_context, module, sig, topic):
    probe = Probe(ros_context)
    received = probe.collect(topic, JointState)
    node = start_node(module, tmp_path, {'real_time_factor': 1.0} if module == 'motor_sim' else {})
    try:
        assert probe.spin_until(lambda: probe.node.count_publishers(topic) >= 1 or not node.running())
        if module == 'motor_sim':
            assert probe.spin_until(lambda: len(received) >= 3)
        node.signal(sig)
        code = node.wait(TIMEOUT)
    finally:
        node.stop()
        probe.close()
    assert code == 0, node.stderr_text()
    assert node.stats is not None and node.stats['node'] == module
    if module == 'motor_sim':
        assert node.stats['published'][topics.ENCODER] >= len(received) >= 3


def test_interrupted_runner_stops_the_nodes_in_order_and_reports(tmp_path):
    runner = subprocess.Popen(
        [sys.executable, '-m', 'rukf_ros.runner.closed_loop', '--duration', '1000', '--no-record',
         '--output', str(tmp_path / 'run')],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=child_environment())
    try:
        first = runner.stdout.readline()
        assert 'started' in first, first
        time.sleep(3.0)            # let it run a little (any amount will do)
        runner.send_signal(signal.SIGINT)
        out, _ = runner.communicate(timeout=60)
    finally:
        if runner.poll() is None:
            runner.kill()
    assert runner.returncode == 1          # interrupted runs do not count as a success
    assert 'exit codes: motor_sim 0, rukf_estimator 0, controller 0' in out, out
    assert 'tracking RMS' in out
