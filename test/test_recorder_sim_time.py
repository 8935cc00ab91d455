"""The recorder on simulated time (issue 22 item 9): messages received before the first /clock are written with
the first simulated time, never with log time 0 (a bag of "0.000 .. 208.810 s", 146 messages at 0); a recording
that never sees a /clock writes them at the wall time of the close. In process, through rclpy."""
import time

from ros_helpers import Probe, encoder_msg, overrides
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from rukf_ros.bag.reader import BagReader
from rukf_ros.nodes import topics
from rukf_ros.nodes.qos import CLOCK_QOS
from rukf_ros.nodes.recorder import Recorder

FIRST_CLOCK_NS = 7_000_000_000


def _record(context, bag, clock_ticks):
    recorder = Recorder(context=context, parameter_overrides=overrides(
        output=str(bag), topics=[topics.CLOCK, topics.ENCODER], use_sim_time=True))
    probe = Probe(context, recorder)
    encoder = probe.publisher(topics.ENCODER, JointState)
    clock = probe.publisher(topics.CLOCK, Clock, CLOCK_QOS)
    assert probe.spin_until(lambda: len(recorder._active) == 2)
    probe.wait_for_match(topics.ENCODER)
    probe.wait_for_match(topics.CLOCK)

    def send(msgs, publisher):
        before = sum(recorder.counters.received.values()) + len(recorder._before_time)
        for msg in msgs:
            publisher.publish(msg)
        deadline = time.monotonic() + 30.0
        while sum(recorder.counters.received.values()) + len(recorder._before_time) < before + len(msgs):
            assert time.monotonic() < deadline
            recorder._drain()

    send([encoder_msg(k * 1e-3, 0.0) for k in range(5)], encoder)        # before any /clock
    for tick in clock_ticks:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(tick, 1_000_000_000)
        send([msg], clock)
        send([encoder_msg(tick * 1e-9, 0.0)], encoder)
    return recorder, probe, time.time_ns()


def test_messages_before_the_first_clock_get_its_time(ros_context, tmp_path):
    recorder, probe, _ = _record(ros_context, tmp_path / 'bag', [FIRST_CLOCK_NS, FIRST_CLOCK_NS + 1_000_000])
    assert not recorder._before_time
    recorder.writer.close()
    probe.close()
    times = [log_time for _, log_time, _ in BagReader(tmp_path / 'bag').messages()]
    assert len(times) == 9 and min(times) == FIRST_CLOCK_NS, times


def test_without_any_clock_they_are_written_at_the_close(ros_context, tmp_path):
    recorder, probe, before_close = _record(ros_context, tmp_path / 'bag', [])
    assert len(recorder._before_time) == 5
    recorder._write_held()
    recorder.writer.close()
    probe.close()
    times = [log_time for _, log_time, _ in BagReader(tmp_path / 'bag').messages()]
    assert len(times) == 5 and min(times) >= before_close
