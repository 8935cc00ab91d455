"""The nodes' own CDR codec against rclpy's serializer (the independent truth): what the writer
encodes deserializes to the same JointState, and what rclpy serializes decodes to its fields."""
import math

import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from rukf_ros.nodes.cdr import JointStateWriter, decode_joint_state, encode_clock, read_joint_cdr
from rukf_ros.nodes.joint_state import BadMessage, joint_state, ns_to_time

CASES = [
    (['motor_joint'], [0.25], [], []),
    (['motor_joint'], [], [], [-1.5]),
    (['motor_joint'], [1.0], [2.0], [3.0]),
    (['motor_joint', 'motor_joint_std'], [1.0, 0.1], [2.0, 0.2], [3.0, 0.3]),
    (['alpha0', 'alpha1', 'alpha2', 'alpha0_std', 'alpha1_std', 'alpha2_std'],
     [0.3, 0.2, 0.02, 1e-3, 2e-3, 3e-4], [], []),
    (['a', 'bb', 'ccc'], [], [1.0, -2.0, 1e300], []),
    ([], [], [], []),
]


def _fields(msg: JointState):
    return (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id, list(msg.name),
            list(msg.position), list(msg.velocity), list(msg.effort))


@pytest.mark.parametrize('frame_id', ['', 'x', 'base_link_7'])
@pytest.mark.parametrize('names, position, velocity, effort', CASES)
def test_writer_bytes_deserialize_to_the_message(names, position, velocity, effort, frame_id):
    stamp = 12 * 1_000_000_000 + 345_678_901
    writer = JointStateWriter(names, (len(position), len(velocity), len(effort)), frame_id=frame_id)
    data = writer.encode(stamp, *position, *velocity, *effort)
    expected = joint_state(stamp, names, position, velocity, effort)
    expected.header.frame_id = frame_id
    assert _fields(deserialize_message(data, JointState)) == _fields(expected)
    # (bytes are not compared: Fast CDR leaves its alignment padding uninitialised)


@pytest.mark.parametrize('frame_id', ['', 'odom'])
@pytest.mark.parametrize('names, position, velocity, effort', CASES)
def test_decoder_reads_what_rclpy_serializes(names, position, velocity, effort, frame_id):
    msg = joint_state(7_000_000_123, names, position, velocity, effort)
    msg.header.frame_id = frame_id
    sec, nanosec, got_names, got_position, got_velocity, got_effort = decode_joint_state(
        serialize_message(msg))
    assert (sec, nanosec, '', list(got_names), list(got_position), list(got_velocity),
            list(got_effort)) == (7, 123, '', names, position, velocity, effort)


def test_clock_bytes_deserialize_to_the_clock():
    for stamp in (0, 1, 999_999_999, 3_600 * 1_000_000_000 + 17):
        got = deserialize_message(encode_clock(stamp), Clock)
        assert (got.clock.sec, got.clock.nanosec) == divmod(stamp, 1_000_000_000)
        assert serialize_message(Clock(clock=ns_to_time(stamp)))[:12] == encode_clock(stamp)  # no padding


def test_garbage_is_malformed_not_a_crash():
    good = serialize_message(joint_state(5, ['motor_joint'], position=[1.0]))
    for data in (b'', b'\x00\x01\x00\x00', b'\x01\x00\x00\x00' + good[4:], good[:20],
                 good[:12] + b'\xff\xff\xff\x7f' + good[16:], bytes(range(256)) * 2):
        with pytest.raises(BadMessage) as caught:
            read_joint_cdr(data, 'motor_joint', ('position',))
        assert caught.value.reason == 'malformed'


def test_read_joint_cdr_checks_like_read_joint():
    cases = {
        'non_finite': joint_state(5, ['motor_joint'], position=[math.nan]),
        'empty': joint_state(5, ['motor_joint'], position=[]),
        'mismatched_arrays': joint_state(5, ['motor_joint'], position=[1.0, 2.0]),
        'unknown_joint': joint_state(5, ['wheel'], position=[1.0]),
        'bad_stamp': joint_state(-1, ['motor_joint'], position=[1.0]),
    }
    for reason, msg in cases.items():
        with pytest.raises(BadMessage) as caught:
            read_joint_cdr(serialize_message(msg), 'motor_joint', ('position',))
        assert caught.value.reason == reason
    late = joint_state(5, ['motor_joint'], position=[1.0])
    late.header.stamp.nanosec = 1_000_000_000
    with pytest.raises(BadMessage, match='bad_stamp'):
        read_joint_cdr(serialize_message(late), 'motor_joint', ('position',))
    ok = joint_state(9, ['other', 'motor_joint'], position=[0.0, 0.5], velocity=[1.0, -2.0])
    assert read_joint_cdr(serialize_message(ok), 'motor_joint', ('position', 'velocity')) == \
        (9, 0.5, -2.0)


def test_writer_refuses_the_wrong_number_of_values():
    with pytest.raises(ValueError, match='2 values expected'):
        JointStateWriter(['a'], (1, 1, 0)).encode(0, 1.0)


def test_decoder_with_remembered_names_still_reads_each_message():
    """Names are remembered per topic layout; messages that share a prefix of it, or change it
    from one message to the next, must still decode to their own fields."""
    messages = [joint_state(1, ['motor_joint'], position=[1.0]),
                joint_state(2, ['motor_joint', 'motor_joint_std'], [1.0, 2.0], [3.0, 4.0]),
                joint_state(3, ['motor_joint'], position=[], effort=[5.0]),
                joint_state(4, ['motor_joint2'], position=[6.0]),
                joint_state(5, ['motor'], velocity=[7.0])]
    for name_count in range(1, 12):   # more layouts than are remembered
        messages.append(joint_state(10 + name_count, [f'j{i}' for i in range(name_count)],
                                    position=[float(i) for i in range(name_count)]))
    for msg in messages * 3:
        sec, nanosec, names, position, velocity, effort = decode_joint_state(
            JointStateWriter(msg.name, (len(msg.position), len(msg.velocity), len(msg.effort)))
            .encode(msg.header.stamp.nanosec, *msg.position, *msg.velocity, *msg.effort))
        assert (nanosec, list(names), list(position), list(velocity), list(effort)) == \
            (msg.header.stamp.nanosec, list(msg.name), list(msg.position), list(msg.velocity),
             list(msg.effort))
