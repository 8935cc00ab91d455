"""Fuzz the recorder's message path in process (hypothesis, derandomized): whatever bytes arrive on a recorded
topic — valid JointStates, garbage, truncated or empty payloads, a /clock that is not a Clock or runs backwards,
receive times anywhere — the recorder never raises, counts every message it got, and the bag it closes opens in
rosbags and in mcap with exactly those messages, byte for byte, in receive order. Size: RUKF_FUZZ_MESSAGES
(default 10 000 messages per run), as for the other nodes."""
import os

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from rclpy.parameter import Parameter
from rosbags.highlevel import AnyReader

from rukf_ros.bag import metadata as md
from rukf_ros.cdr import JointStateWriter, encode_clock
from rukf_ros.nodes.recorder import Recorder

MESSAGES = int(os.environ.get('RUKF_FUZZ_MESSAGES', '10000'))
PROGRAMS = 20
TOPICS = (('/motor/encoder', 'sensor_msgs/msg/JointState'), ('/clock', 'rosgraph_msgs/msg/Clock'))
WRITER = JointStateWriter(['motor_joint'], (1, 0, 1))
STAMP_MAX = (2 ** 31 - 1) * 1_000_000_000   # a header stamp's seconds are an int32

payloads = st.one_of(
    st.builds(lambda s, a, u: WRITER.encode(s, a, u), st.integers(0, STAMP_MAX), st.floats(), st.floats()),
    st.builds(encode_clock, st.integers(0, STAMP_MAX)),
    st.binary(max_size=64),
    st.just(b''),
)
events = st.tuples(st.sampled_from([0, 1]), payloads, st.integers(-1, 2 ** 63 - 1))


@settings(max_examples=PROGRAMS, derandomize=True, database=None, deadline=None,
          suppress_health_check=list(HealthCheck), phases=[p for p in settings.default.phases if p.name != 'shrink'])
@given(program=st.lists(events, min_size=MESSAGES // PROGRAMS, max_size=MESSAGES // PROGRAMS),
       sim_time=st.booleans())
def test_recorder_keeps_every_message_whatever_it_holds(ros_context, tmp_path_factory, program, sim_time):
    out = tmp_path_factory.mktemp('fuzz') / 'bag'
    node = Recorder(context=ros_context, parameter_overrides=[
        Parameter('output', value=str(out)), Parameter('use_sim_time', value=sim_time),
        Parameter('topics', value=[name for name, _ in TOPICS])])
    try:
        callbacks = []
        for name, msgtype in TOPICS:      # what discovery does once a publisher appears
            topic_id = node.writer.add_topic(name, msgtype, [md.qos_profile(depth=100)])
            node._topic_ids[name] = topic_id
            callbacks.append(node._callback(name, topic_id))
        sent = {name: [] for name, _ in TOPICS}
        for which, data, received_ns in program:
            name = TOPICS[which][0]
            callbacks[which](data, {'received_timestamp': received_ns if received_ns >= 0 else None,
                                    'source_timestamp': received_ns})
            sent[name].append(data)
        for name, _ in TOPICS:
            assert node.counters.received[name] == len(sent[name])
    finally:
        node.writer.close()
        node.destroy_node()
    recorded = {name: [] for name, _ in TOPICS}
    for path in sorted(out.glob('*.mcap')):
        with open(path, 'rb') as stream:
            for _, channel, message in make_reader(stream).iter_messages(log_time_order=False):
                recorded[channel.topic].append(bytes(message.data))
    assert recorded == sent
    with AnyReader([out]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == {name: len(messages) for name, messages in sent.items() if messages}
