"""The runner's monitor node: what it counts as the run's progress."""
import pytest
from ros_helpers import Probe, encoder_msg
from sensor_msgs.msg import JointState

from rukf_ros.nodes import topics
from rukf_ros.runner.monitor import Monitor


@pytest.mark.parametrize('start', [0.0, 1.798e9], ids=['simulated time', 'wall stamps'])
def test_progress_counts_from_the_first_stamp(ros_context, start):
    # A live run stamps with the wall clock: its progress line read "simulated 1798071561.8 s of 5 s".
    monitor = Monitor()
    probe = Probe(ros_context)
    try:
        publisher = probe.publisher(topics.TRUE_STATE, JointState)
        probe.wait_for_match(topics.TRUE_STATE)
        for k in range(10):
            publisher.publish(encoder_msg(start + k * 1e-3, 0.0))
        assert probe.spin_until(lambda: monitor.received[topics.TRUE_STATE] == 10)
        assert monitor.elapsed() == pytest.approx(9e-3, abs=1e-6)
    finally:
        probe.close()
        monitor.close(settle=0.0)
