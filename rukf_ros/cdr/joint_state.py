"""``sensor_msgs/JointState`` on the wire: the type of every data topic of the closed loop.

Layout (:mod:`~rukf_ros.cdr.wire` rules; offsets include the 4-byte header)::

    int32 sec, uint32 nanosec, string frame_id, uint32 n, n x string name,
    uint32 n, [pad to 8] n x float64 position, ... velocity, ... effort

* :class:`JointStateWriter` one precompiled ``struct`` layout per (names, array sizes, frame id): one
  ``pack`` per message, for the nodes' 1 kHz publishers;
* :func:`encode` any fields (a writer per layout, kept for reuse);
* :func:`decode` any JointState to :class:`JointStateFields` (:func:`decode_tuple`: the same as a plain
  tuple, for the nodes' inputs); a topic repeats its frame id and names in every message, so recently
  seen name sections are compared as bytes instead of parsed again;
* :func:`decode_batch` many messages of one topic to numpy arrays in one view when they share a layout.

Every failure is a :class:`~rukf_ros.cdr.wire.CdrError`. Trailing bytes are ignored, as Fast CDR does
(``rclpy.serialize_message`` pads to an estimated size). Checked against rclpy and rosbags in
test/test_cdr.py.
"""
import struct
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .wire import HEADER, LITTLE_ENDIAN, NS_PER_S, STAMP, U32, CdrError, check_header, pad

_FLOATS = {n: struct.Struct(f'<{n}d') for n in range(1, 17)}
#: Recently seen ``(name section bytes from offset 12, frame_id, names, offset after the names)``.
_NAME_SECTIONS: list[tuple] = []
_NAME_SECTIONS_KEPT = 8
_WRITERS: dict[tuple, 'JointStateWriter'] = {}
_WRITERS_KEPT = 64
_tuple_new = tuple.__new__


def _floats(n: int) -> struct.Struct:
    layout = _FLOATS.get(n)
    return layout if layout is not None else struct.Struct(f'<{n}d')


class JointStateFields(NamedTuple):
    """One decoded message; the arrays as tuples of floats (``frame_id`` last: the nodes take the first six)."""
    sec: int
    nanosec: int
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]
    frame_id: str

    @property
    def stamp_ns(self) -> int:
        """The header stamp in integer nanoseconds."""
        return self.sec * NS_PER_S + self.nanosec


class JointStateBatch(NamedTuple):
    """Many messages of one topic. Shapes: ``stamp_ns`` (T,), ``position``/``velocity``/``effort`` (T, k)
    (rows shorter than the widest padded with NaN); ``name`` from the first message."""
    stamp_ns: np.ndarray
    name: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class JointStateWriter:
    """Encodes JointStates with fixed names and array sizes: ``encode(stamp_ns, *values)``, values
    being position, then velocity, then effort (``sizes`` of each), as floats."""

    def __init__(self, names: Sequence[str], sizes: tuple[int, int, int], frame_id: str = ''):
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
            put(b'\x00' * pad(offset, 4) + U32.pack(len(raw)) + raw)

        put_string(frame_id)
        put(b'\x00' * pad(offset, 4) + U32.pack(len(self.names)))
        for name in self.names:
            put_string(name)
        for n in self.sizes:
            put(b'\x00' * pad(offset, 4) + U32.pack(n))
            if n:
                put(b'\x00' * pad(offset, 8))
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
        """The CDR bytes of one JointState stamped ``stamp_ns`` (ns) holding ``values`` (``count`` floats)."""
        if len(values) != self.count:
            raise ValueError(f'JointStateWriter{self.names}: {self.count} values expected, '
                             f'got {len(values)}')
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        args = [HEADER, sec, nanosec]
        start = 0
        constants = iter(self._constants)
        for n in self.sizes:
            if n:
                args.append(next(constants))
                args.extend(values[start:start + n])
                start += n
        args.extend(constants)          # the trailing counts of empty sequences, if any
        return self._layout.pack(*args)


def encode(stamp_ns: int, name: Sequence[str], position: Sequence[float] = (),
           velocity: Sequence[float] = (), effort: Sequence[float] = (), frame_id: str = '') -> bytes:
    """Fields -> CDR bytes, as rclpy / Fast DDS put them on the wire (padding zeroed)."""
    key = (tuple(name), len(position), len(velocity), len(effort), frame_id)
    writer = _WRITERS.get(key)
    if writer is None:
        if len(_WRITERS) >= _WRITERS_KEPT:
            _WRITERS.clear()
        writer = _WRITERS[key] = JointStateWriter(key[0], key[1:4], frame_id)
    return writer.encode(int(stamp_ns), *position, *velocity, *effort)


def _names(data: bytes, size: int):
    """``(frame_id, names, offset after them)``, parsed from offset 12 on."""
    (length,) = U32.unpack_from(data, 12)
    offset = 16 + length
    if length == 0 or offset > size:
        raise CdrError('JointState: bad frame_id length')
    frame_id = data[16:offset - 1].decode()
    offset += pad(offset, 4)
    (count,) = U32.unpack_from(data, offset)
    offset += 4
    if count > size:
        raise CdrError('JointState: bad name count')
    names = []
    for _ in range(count):
        offset += pad(offset, 4)
        (length,) = U32.unpack_from(data, offset)
        offset += 4
        if length == 0 or offset + length > size:
            raise CdrError('JointState: bad name length')
        names.append(data[offset:offset + length - 1].decode())
        offset += length
    return frame_id, tuple(names), offset


def _name_section(data: bytes, size: int):
    """``(frame_id, names, offset after them)``: remembered if this section was seen recently, else parsed
    (and remembered)."""
    for section, frame_id, names, offset in _NAME_SECTIONS:
        if data.startswith(section, 12):
            return frame_id, names, offset
    frame_id, names, offset = _names(data, size)
    if len(_NAME_SECTIONS) >= _NAME_SECTIONS_KEPT:
        _NAME_SECTIONS.pop()
    _NAME_SECTIONS.insert(0, (data[12:offset], frame_id, names, offset))
    return frame_id, names, offset


def decode(data: bytes) -> JointStateFields:
    """CDR bytes -> fields; :class:`~rukf_ros.cdr.wire.CdrError` on anything that is not a little-endian
    JointState."""
    return _tuple_new(JointStateFields, decode_tuple(data))


def header_stamp(data: bytes):
    """The header stamp (integer ns) of serialized bytes, without decoding the rest; None when they are too
    short or not little-endian CDR (a message read in full later is refused with its reason)."""
    if len(data) < 12 or data[0:2] != LITTLE_ENDIAN:
        return None
    sec, nanosec = STAMP.unpack_from(data, 4)
    return sec * NS_PER_S + nanosec


def decode_tuple(data: bytes) -> tuple:
    """:func:`decode` as a plain tuple in the order of :class:`JointStateFields`, for the nodes' 1 kHz
    inputs (a plain tuple unpacks faster than a named one). The arrays are read inline, not through
    :func:`_walk`."""
    if type(data) is not bytes:
        data = bytes(data)
    size = len(data)
    if size < 16 or data[0:2] != LITTLE_ENDIAN:
        check_header(data, 16, 'JointState')    # raises, saying which
    try:
        sec, nanosec = STAMP.unpack_from(data, 4)
        # _name_section's lookup inlined (the hot path); the loop variables are read after the break
        for section, frame_id, names, offset in _NAME_SECTIONS:  # noqa: B007
            if data.startswith(section, 12):
                break
        else:
            frame_id, names, offset = _name_section(data, size)
        fields = [sec, nanosec, names]
        for _ in range(3):
            offset += (4 - offset) % 4
            (count,) = U32.unpack_from(data, offset)
            offset += 4
            if count:
                offset += (4 - offset) % 8
                if offset + 8 * count > size:
                    raise CdrError('JointState: sequence runs past the end')
                fields.append(_floats(count).unpack_from(data, offset))
                offset += 8 * count
            else:
                fields.append(())
    except (struct.error, UnicodeDecodeError) as exc:
        raise CdrError(f'JointState: truncated or garbled ({exc})') from None
    fields.append(frame_id)
    return tuple(fields)


def _walk(data: bytes):
    """:func:`decode`'s validated walk, returning ``(names, spans)`` instead of the values: ``spans`` is
    ``[(offset, count)] * 3`` of the position, velocity and effort float64 sequences."""
    size = len(data)
    if size < 16 or data[0:2] != LITTLE_ENDIAN:
        check_header(data, 16, 'JointState')
    try:
        _, names, offset = _name_section(data, size)
        spans = []
        for _ in range(3):
            offset += pad(offset, 4)
            (count,) = U32.unpack_from(data, offset)
            offset += 4
            if count:
                offset += pad(offset, 8)
                if offset + 8 * count > size:
                    raise CdrError('JointState: sequence runs past the end')
            spans.append((offset, count))
            offset += 8 * count
    except (struct.error, UnicodeDecodeError) as exc:
        raise CdrError(f'JointState: truncated or garbled ({exc})') from None
    return names, spans


def _padded(rows) -> np.ndarray:
    width = max((len(r) for r in rows), default=0)
    out = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        out[i, :len(r)] = r
    return out


def decode_batch(messages: Sequence[bytes]) -> JointStateBatch:
    """Decode many messages at once. When all share one layout (same length, names and frame id, the
    normal case for a topic) the floats are read with one numpy view over all messages, ~20x faster
    than :func:`decode` per message; otherwise each message is decoded on its own. Raises
    :class:`~rukf_ros.cdr.wire.CdrError` like :func:`decode`."""
    count = len(messages)
    if count == 0:
        empty = np.zeros((0, 0))
        return JointStateBatch(np.zeros(0, dtype=np.int64), (), empty, empty, empty.copy())
    first_name, spans = _walk(bytes(messages[0]))
    size = len(messages[0])
    if all(len(m) == size for m in messages):
        table = np.frombuffer(b''.join(messages), dtype=np.uint8).reshape(count, size)
        varying = np.zeros(size, dtype=bool)
        varying[4:12] = True  # the stamp
        for off, n in spans:
            varying[off:off + 8 * n] = True
        fixed = table[:, ~varying]
        if np.array_equal(fixed, np.broadcast_to(fixed[0], fixed.shape)):
            stamp = np.ascontiguousarray(table[:, 4:12]).view('<i4')
            stamp_ns = stamp[:, 0].astype(np.int64) * NS_PER_S + stamp[:, 1].view('<u4').astype(np.int64)
            arrays = [np.ascontiguousarray(table[:, off:off + 8 * n]).view('<f8').reshape(count, n)
                      for off, n in spans]
            return JointStateBatch(stamp_ns, first_name, *arrays)
    decoded = [decode(m) for m in messages]
    return JointStateBatch(np.array([d.stamp_ns for d in decoded], dtype=np.int64), first_name,
                           _padded([d.position for d in decoded]), _padded([d.velocity for d in decoded]),
                           _padded([d.effort for d in decoded]))
