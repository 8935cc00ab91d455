"""Serialized (CDR) ``sensor_msgs/JointState`` and ``rosgraph_msgs/Clock`` for the 1 kHz hot paths.

rclpy converts every typed message between Python objects and C structs on publish and take
(~20-30 us each way per JointState); publishing ``bytes`` and subscribing with ``raw=True`` skips
both. The nodes therefore build the wire bytes themselves and read incoming bytes themselves:

* :class:`JointStateWriter`: one precompiled ``struct`` layout per (names, array sizes), one
  ``pack`` call per message;
* :func:`decode_joint_state`: any little-endian JointState (other frame ids, names and sizes too),
  raising :class:`~rukf_ros.nodes.joint_state.BadMessage` (``malformed``) on bytes that are not one;
* :func:`encode_clock`.

Layout (XCDR1 little endian, as Fast DDS writes it; alignment counted after the 4-byte
encapsulation header; empty sequences carry no padding)::

    int32 sec, uint32 nanosec, string frame_id, uint32 n, n x string name,
    uint32 n, [pad to 8] n x float64 position, ... velocity, ... effort

Checked against rclpy's own serialize_message/deserialize_message in test/test_node_cdr.py.
"""
import struct
from typing import Sequence, Tuple

from rukf_ros.nodes.joint_state import BadMessage, check_joint

_HEADER = b'\x00\x01\x00\x00'          # CDR, little endian
_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')
_CLOCK = struct.Struct('<4siI')
_FLOATS = {n: struct.Struct(f'<{n}d') for n in range(1, 17)}


def _floats(n: int) -> struct.Struct:
    layout = _FLOATS.get(n)
    return layout if layout is not None else struct.Struct(f'<{n}d')


def _pad(offset: int, size: int) -> int:
    """Bytes of padding before an item of ``size`` at ``offset`` (offsets include the header)."""
    return (-(offset - 4)) % size


def encode_clock(stamp_ns: int) -> bytes:
    """``rosgraph_msgs/Clock`` with ``clock = stamp_ns``."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return _CLOCK.pack(_HEADER, sec, nanosec)


class JointStateWriter:
    """Encodes JointStates with fixed names and array sizes: ``encode(stamp_ns, *values)``, values
    being position, then velocity, then effort (``sizes`` of each), as floats."""

    def __init__(self, names: Sequence[str], sizes: Tuple[int, int, int], frame_id: str = ''):
        self.names = tuple(names)
        self.sizes = tuple(int(n) for n in sizes)
        self.count = sum(self.sizes)
        fmt = ['<4siI']
        constants = []                  # the bytes between the stamp and the values, in order
        chunk = bytearray()
        offset = 12

        def put(data: bytes):
            nonlocal offset
            chunk.extend(data)
            offset += len(data)

        def put_string(text: str):
            raw = text.encode() + b'\x00'
            put(b'\x00' * _pad(offset, 4) + _U32.pack(len(raw)) + raw)

        put_string(frame_id)
        put(b'\x00' * _pad(offset, 4) + _U32.pack(len(self.names)))
        for name in self.names:
            put_string(name)
        for n in self.sizes:
            put(b'\x00' * _pad(offset, 4) + _U32.pack(n))
            if n:
                put(b'\x00' * _pad(offset, 8))
                fmt.append(f'{len(chunk)}s')
                constants.append(bytes(chunk))
                chunk.clear()
                fmt.append(f'{n}d')
                offset += 8 * n
        if chunk:
            fmt.append(f'{len(chunk)}s')
            constants.append(bytes(chunk))
        self._layout = struct.Struct(''.join(fmt))
        # pack(header, sec, nanosec, constant, values..., constant, values..., [trailing constant])
        self._constants = constants

    def encode(self, stamp_ns: int, *values: float) -> bytes:
        if len(values) != self.count:
            raise ValueError(f'JointStateWriter{self.names}: {self.count} values expected, '
                             f'got {len(values)}')
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        args = [_HEADER, sec, nanosec]
        start = 0
        constants = iter(self._constants)
        for n in self.sizes:
            if n:
                args.append(next(constants))
                args.extend(values[start:start + n])
                start += n
        args.extend(constants)          # the trailing counts of empty sequences, if any
        return self._layout.pack(*args)


#: Recently seen (frame id + names) sections and their names: a topic repeats the same names in
#: every message, so they are compared as bytes instead of parsed again.
_NAME_SECTIONS: list = []
_NAME_SECTIONS_KEPT = 8


def decode_joint_state(data: bytes):
    """``(sec, nanosec, names, position, velocity, effort)`` of a serialized JointState; names and
    arrays as tuples. Raises ``BadMessage('malformed')`` on bytes that are not one."""
    size = len(data)
    if size < 16 or data[0:2] != b'\x00\x01':
        raise BadMessage('malformed', 'not a little-endian CDR message')
    try:
        sec, nanosec = _STAMP.unpack_from(data, 4)
        for section, names, end in _NAME_SECTIONS:
            if data.startswith(section, 12):
                return (sec, nanosec, names, *_read_arrays(data, end, size))
        names, end = _read_names(data, size)
        if len(_NAME_SECTIONS) >= _NAME_SECTIONS_KEPT:
            _NAME_SECTIONS.pop()
        _NAME_SECTIONS.insert(0, (bytes(data[12:end]), names, end))
        return (sec, nanosec, names, *_read_arrays(data, end, size))
    except (struct.error, UnicodeDecodeError) as exc:
        raise BadMessage('malformed', f'truncated or garbled JointState ({exc})') from None


def _read_names(data: bytes, size: int):
    """``(names, offset after them)``, from the frame id on."""
    (length,) = _U32.unpack_from(data, 12)
    offset = 16 + length
    if length == 0 or offset > size:
        raise BadMessage('malformed', 'bad frame_id length')
    offset += _pad(offset, 4)
    (count,) = _U32.unpack_from(data, offset)
    offset += 4
    if count > size:
        raise BadMessage('malformed', 'bad name count')
    names = []
    for _ in range(count):
        offset += _pad(offset, 4)
        (length,) = _U32.unpack_from(data, offset)
        offset += 4
        if length == 0 or offset + length > size:
            raise BadMessage('malformed', 'bad name length')
        names.append(bytes(data[offset:offset + length - 1]).decode())
        offset += length
    return tuple(names), offset


def _read_arrays(data: bytes, offset: int, size: int):
    """position, velocity, effort from ``offset`` (just after the names)."""
    arrays = []
    for _ in range(3):
        offset += _pad(offset, 4)
        (count,) = _U32.unpack_from(data, offset)
        offset += 4
        if count:
            offset += _pad(offset, 8)
            if offset + 8 * count > size:
                raise BadMessage('malformed', 'sequence runs past the end')
            arrays.append(_floats(count).unpack_from(data, offset))
            offset += 8 * count
        else:
            arrays.append(())
    return arrays


def read_joint_cdr(data: bytes, joint: str, fields: Sequence[str]) -> tuple:
    """:func:`~rukf_ros.nodes.joint_state.read_joint` on serialized bytes (same checks, same
    reasons, plus ``malformed``)."""
    sec, nanosec, names, position, velocity, effort = decode_joint_state(data)
    return check_joint(sec, nanosec, names, position, velocity, effort, joint, fields)
