"""The backlog of an estimator behind (rukf_ros.motor_estimator.backlog): bounded, shed oldest first and counted,
the newest always kept, an unreadable stamp never shed for its age; the stamp read without decoding."""
import pytest

from rukf_ros.cdr import JointStateWriter
from rukf_ros.cdr.joint_state import header_stamp
from rukf_ros.motor_estimator.backlog import Backlog


def _stamps(backlog):
    return [stamp for stamp, _, _ in backlog.items]


def test_beyond_its_limit_the_oldest_message_is_shed_and_counted():
    backlog = Backlog(3)
    for k in range(5):
        backlog.add(k, b'', 0.0)
    assert _stamps(backlog) == [2, 3, 4]
    assert backlog.shed == 2


def test_stale_messages_are_shed_oldest_first_but_the_newest_is_kept():
    backlog = Backlog(10)
    for k in range(5):
        backlog.add(k, b'', 0.0)
    assert backlog.shed_stale(lambda stamp: stamp < 3) == 3
    assert _stamps(backlog) == [3, 4]
    assert backlog.shed_stale(lambda stamp: True) == 1      # everything stale: the newest stays
    assert _stamps(backlog) == [4]
    assert backlog.shed == 4
    assert backlog.pop() == (4, b'', 0.0) and len(backlog) == 0


def test_an_unreadable_stamp_stops_shedding_by_age():
    backlog = Backlog(10)
    for stamp in (1, None, 2):
        backlog.add(stamp, b'', 0.0)
    assert backlog.shed_stale(lambda stamp: True) == 1
    assert _stamps(backlog) == [None, 2]        # decoded later, refused there with its reason


def test_a_limit_below_one_is_refused():
    with pytest.raises(ValueError, match='at least 1'):
        Backlog(0)


def test_the_header_stamp_is_read_without_decoding_the_rest():
    data = JointStateWriter(['motor_joint'], (1, 0, 1)).encode(1_234_567_890_123, 0.5, 0.1)
    assert header_stamp(data) == 1_234_567_890_123
    assert header_stamp(data[:8]) is None
    assert header_stamp(b'\x01\x00' + data[2:]) is None      # big-endian or garbage: not read
