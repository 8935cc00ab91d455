"""rukf_ros.cdr against two independent truths, rclpy's serializer and the rosbags typestore: what the
writers encode deserializes to the same message (and equals rosbags' bytes), what rclpy serializes decodes
to its fields; batch decoding equals single decoding; broken bytes are one CdrError; the nodes' checks on
serialized bytes (read_joint_cdr) give the reasons read_joint gives."""
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from rukf_ros.bag.types import CLOCK, JOINT_STATE, serialize, typestore
from rukf_ros.cdr import CdrError, JointStateWriter, decode_clock, encode_clock
from rukf_ros.cdr import joint_state as jsc
from rukf_ros.nodes.joint_state import BadMessage, decode_joint_state, joint_state, ns_to_time, read_joint_cdr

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


CLOCK_STAMPS = (0, 1, 999_999_999, 3_600 * 1_000_000_000 + 17, (2**31 - 1) * 1_000_000_000)


@pytest.mark.parametrize('stamp', CLOCK_STAMPS)
def test_clock_bytes_deserialize_to_the_clock(stamp):
    got = deserialize_message(encode_clock(stamp), Clock)
    assert (got.clock.sec, got.clock.nanosec) == divmod(stamp, 1_000_000_000)
    assert serialize_message(Clock(clock=ns_to_time(stamp)))[:12] == encode_clock(stamp)  # no padding
    store = typestore()
    sec, nanosec = divmod(stamp, 1_000_000_000)
    theirs = serialize(store.types[CLOCK](clock=store.types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)),
                       CLOCK)
    assert encode_clock(stamp) == theirs


@pytest.mark.parametrize('stamp', CLOCK_STAMPS)
def test_clock_decodes_what_rclpy_serializes(stamp):
    assert decode_clock(serialize_message(Clock(clock=ns_to_time(stamp)))) == stamp


@pytest.mark.parametrize('bad', [b'', b'\x00\x01\x00\x00\x01', b'\x01\x00\x00\x00' + bytes(8)])
def test_clock_garbage_is_a_cdr_error(bad):
    with pytest.raises(CdrError):
        decode_clock(bad)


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


def test_garbage_is_one_cdr_error_naming_the_message():
    good = serialize_message(joint_state(5, ['motor_joint'], position=[1.0]))
    for data in (b'', b'\x01\x00\x00\x00' + good[4:], good[:20], good[:12] + b'\xff\xff\xff\x7f' + good[16:]):
        with pytest.raises(CdrError, match='^JointState: '):
            jsc.decode(data)
    assert issubclass(CdrError, ValueError)      # the bag tools report ValueError from a decode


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


# -- against the rosbags typestore (the bag layer's truth) --------------------------------------------

BAG_CASES = [
    dict(stamp_ns=0, name=['motor_joint'], position=[1.25]),
    dict(stamp_ns=1_500_000_001, name=['motor_joint'], effort=[-0.4]),
    dict(stamp_ns=7, name=['motor_joint', 'motor_joint_std'], position=[1.0, 2.0], velocity=[3.0, 4.0],
         effort=[5.0, 6.0], frame_id='abc'),
    dict(stamp_ns=123456789012, name=[], frame_id='odd_len'),
    dict(stamp_ns=5, name=['a', 'bb', 'ccc'], position=[1.0, 2.0, 3.0], velocity=[], effort=[0.5, 0.25, 0.0]),
]


def _rosbags_joint_state(case):
    store = typestore()
    T = store.types
    sec, nsec = divmod(case['stamp_ns'], 1_000_000_000)
    header = T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec),
                                      frame_id=case.get('frame_id', ''))
    return T[JOINT_STATE](header=header, name=list(case['name']),
                          position=np.array(case.get('position', []), dtype=float),
                          velocity=np.array(case.get('velocity', []), dtype=float),
                          effort=np.array(case.get('effort', []), dtype=float))


@pytest.mark.parametrize('case', BAG_CASES)
def test_joint_state_encoding_equals_rosbags_serializer(case):
    theirs = serialize(_rosbags_joint_state(case), JOINT_STATE)
    assert jsc.encode(**case) == theirs
    sizes = tuple(len(case.get(key, [])) for key in ('position', 'velocity', 'effort'))
    writer = JointStateWriter(case['name'], sizes, frame_id=case.get('frame_id', ''))
    values = [*case.get('position', []), *case.get('velocity', []), *case.get('effort', [])]
    assert writer.encode(case['stamp_ns'], *values) == theirs


@pytest.mark.parametrize('case', BAG_CASES)
def test_joint_state_decoding_of_rclpy_bytes(case):
    msg = JointState(name=case['name'], position=case.get('position', []),
                     velocity=case.get('velocity', []), effort=case.get('effort', []))
    msg.header.frame_id = case.get('frame_id', '')
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(case['stamp_ns'], 1_000_000_000)
    for data in (serialize_message(msg), bytearray(serialize_message(msg)), memoryview(serialize_message(msg))):
        fields = jsc.decode(data)
        assert fields.stamp_ns == case['stamp_ns']
        assert (fields.sec, fields.nanosec) == divmod(case['stamp_ns'], 1_000_000_000)
        assert fields.frame_id == case.get('frame_id', '')
        assert fields.name == tuple(case['name'])
        for key in ('position', 'velocity', 'effort'):
            assert getattr(fields, key) == tuple(case.get(key, []))


def test_batch_decoding_matches_single_decoding_on_both_paths():
    uniform = [jsc.encode(k * 1000, ['j', 'j_std'], [k * 0.5, 1.0], [k * -0.25, 2.0]) for k in range(50)]
    mixed = uniform[:10] + [jsc.encode(99, ['j'], [3.0], frame_id='x')] + uniform[10:20]
    for messages in (uniform, mixed):
        batch = jsc.decode_batch(messages)
        singles = [jsc.decode(m) for m in messages]
        assert batch.stamp_ns.tolist() == [s.stamp_ns for s in singles]
        for key in ('position', 'velocity', 'effort'):
            expected = [list(getattr(s, key)) for s in singles]
            width = max(len(e) for e in expected)
            padded = np.array([e + [math.nan] * (width - len(e)) for e in expected])
            np.testing.assert_array_equal(getattr(batch, key), padded)


def test_batch_of_rclpy_bytes_equals_the_messages():
    msgs = [joint_state(k * 1_000_000 + 7, ['motor_joint'], position=[k * 0.1], effort=[-k * 0.5]) for k in range(20)]
    batch = jsc.decode_batch([serialize_message(m) for m in msgs])
    assert batch.name == ('motor_joint',)
    assert batch.stamp_ns.tolist() == [k * 1_000_000 + 7 for k in range(20)]
    np.testing.assert_array_equal(batch.position[:, 0], [m.position[0] for m in msgs])
    np.testing.assert_array_equal(batch.effort[:, 0], [m.effort[0] for m in msgs])
    assert batch.velocity.shape == (20, 0)


@pytest.mark.parametrize('bad', [b'', b'\x00\x01\x00\x00', b'\x01\x00\x00\x00' + bytes(20),
                                 jsc.encode(1, ['abc'], [1.0])[:-3]])
def test_garbled_joint_state_raises_cdr_error(bad):
    with pytest.raises(CdrError):
        jsc.decode(bad)
    with pytest.raises(CdrError):
        jsc.decode_batch([bad])


def test_generic_encode_reuses_a_bounded_set_of_writers():
    for k in range(3 * jsc._WRITERS_KEPT):
        names = [f'j{k}']
        assert jsc.decode(jsc.encode(k, names, [float(k)])).name == tuple(names)
        assert len(jsc._WRITERS) <= jsc._WRITERS_KEPT
