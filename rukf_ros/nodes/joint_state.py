"""Reading and writing the ``sensor_msgs/JointState`` messages of the graph, with input checks.

Readers raise :class:`BadMessage` with a short machine-readable reason (``malformed``, ``empty``,
``mismatched_arrays``, ``unknown_joint``, ``duplicate_joint``, ``non_finite``, ``bad_stamp``); nodes drop the
message and count the reason. Serialized messages (the nodes subscribe with ``raw=True``) are decoded by
:mod:`rukf_ros.cdr.joint_state`; :func:`read_joint_cdr` applies the same checks as :func:`read_joint`.
"""
import math
from collections.abc import Sequence

from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

from rukf_ros.cdr import CdrError
from rukf_ros.cdr.joint_state import decode_tuple as _decode_cdr


class BadMessage(ValueError):
    """A message that cannot be used; ``reason`` is the short name it is counted under."""

    def __init__(self, reason: str, detail: str = '', field: str = ''):
        super().__init__(f'{reason}: {detail}' if detail else reason)
        self.reason = reason
        self.detail = detail
        self.field = field      # the array at fault (position, velocity, effort), '' for the message


def stamp_ns(stamp: Time) -> int:
    """A header stamp as integer nanoseconds (exact: stamps are compared for equality)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_time(ns: int) -> Time:
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def checked_stamp(sec: int, nanosec: int) -> int:
    if nanosec >= 1_000_000_000 or sec < 0:
        raise BadMessage('bad_stamp', f'{sec} s {nanosec} ns')
    return sec * 1_000_000_000 + nanosec


_FIELDS = ('position', 'velocity', 'effort')


def read_joint(msg: JointState, joint: str, fields: Sequence[str]) -> tuple:
    """``(stamp_ns, value per field)`` of ``joint`` in ``msg``; fields among position/velocity/effort.

    The joint must be named; each requested array must hold one value per name, finite.
    """
    stamp = msg.header.stamp
    return check_joint(stamp.sec, stamp.nanosec, msg.name, msg.position, msg.velocity, msg.effort,
                       joint, fields)


def check_joint(sec: int, nanosec: int, names: Sequence[str], position: Sequence[float],
                velocity: Sequence[float], effort: Sequence[float], joint: str,
                fields: Sequence[str]) -> tuple:
    """:func:`read_joint` on the message's parts (shared by typed and serialized messages)."""
    stamp = checked_stamp(sec, nanosec)
    count = len(names)
    if not count:
        raise BadMessage('empty', 'no joint names')
    arrays = (position, velocity, effort)
    for field, array in zip(_FIELDS, arrays):
        if array and len(array) != count:
            raise BadMessage('mismatched_arrays', f'{count} names but {len(array)} {field} values', field)
    try:
        index = names.index(joint)
    except ValueError:
        raise BadMessage('unknown_joint', f'{list(names)} has no {joint!r}') from None
    if joint in names[index + 1:]:
        raise BadMessage('duplicate_joint', f'{joint!r} is named more than once')
    values = []
    for field in fields:
        array = arrays[_FIELDS.index(field)]
        if len(array) == 0:
            raise BadMessage('empty', f'no {field}', field)
        value = float(array[index])
        if not math.isfinite(value):
            raise BadMessage('non_finite', f'{field} = {value}', field)
        values.append(value)
    return (stamp, *values)


def decode_joint_state(data: bytes) -> tuple:
    """``(sec, nanosec, names, position, velocity, effort)`` of a serialized JointState (the parts
    :func:`check_joint` takes), arrays as tuples; ``BadMessage('malformed')`` on bytes that are not one."""
    try:
        return _decode_cdr(data)[:6]
    except CdrError as exc:
        raise BadMessage('malformed', str(exc)) from None


def read_joint_cdr(data: bytes, joint: str, fields: Sequence[str]) -> tuple:
    """:func:`read_joint` on serialized bytes (same checks, same reasons, plus ``malformed``)."""
    try:
        sec, nanosec, names, position, velocity, effort, _ = _decode_cdr(data)
    except CdrError as exc:
        raise BadMessage('malformed', str(exc)) from None
    return check_joint(sec, nanosec, names, position, velocity, effort, joint, fields)


def joint_state(stamp_ns_: int, names: Sequence[str], position: Sequence[float] = (),
                velocity: Sequence[float] = (), effort: Sequence[float] = ()) -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_time(stamp_ns_)
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


def all_finite(values: Sequence[float]) -> bool:
    return all(math.isfinite(v) for v in values)
