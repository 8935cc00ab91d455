"""Fast CDR codec for ``sensor_msgs/msg/JointState``, the type of every data topic of the closed loop.

A 400 s run at 1 kHz holds ~10^6 JointState messages; the generic ``rosbags`` deserialiser costs tens of
microseconds each, this one a few. Layout (XCDR1, little endian, offsets counted after the 4-byte
encapsulation header; every primitive aligned to its size, empty sequences carry no padding)::

    int32 sec, uint32 nanosec, string frame_id,
    uint32 n, n x string name, uint32 n, [pad 8] n x float64 position, ... velocity, ... effort

Checked byte-for-byte against rclpy's own serialiser and the rosbags typestore in
test/test_bag_format.py.
"""
import struct

import numpy as np
from typing import NamedTuple, Sequence, Tuple

_ENCAPSULATION_LE = b'\x00\x01\x00\x00'
_U32 = struct.Struct('<I')
_I32_U32 = struct.Struct('<iI')


class JointStateFields(NamedTuple):
    stamp_ns: int
    frame_id: str
    name: Tuple[str, ...]
    position: Tuple[float, ...]
    velocity: Tuple[float, ...]
    effort: Tuple[float, ...]


def _aligned(offset: int, size: int) -> int:
    # offset counts from the start of the buffer; alignment is relative to the end of the 4-byte header
    rel = offset - 4
    return offset + (-rel) % size


def _walk(data: bytes):
    """Validated walk over one message: ``(sec, nanosec, frame_id, names, spans)``, where ``spans`` is
    ``[(offset, count)] * 3`` of the position, velocity and effort float64 sequences. Raises
    ``ValueError`` on anything that is not a little-endian JointState."""
    if len(data) < 12 or data[:2] != b'\x00\x01':
        raise ValueError('not a little-endian CDR message')
    try:
        sec, nsec = _I32_U32.unpack_from(data, 4)
        off = 12
        (flen,) = _U32.unpack_from(data, off)
        off += 4
        if flen == 0 or off + flen > len(data):
            raise ValueError('bad frame_id length')
        frame_id = data[off:off + flen - 1].decode()
        off = _aligned(off + flen, 4)
        (count,) = _U32.unpack_from(data, off)
        off += 4
        if count > len(data):
            raise ValueError('bad name count')
        names = []
        for _ in range(count):
            off = _aligned(off, 4)
            (slen,) = _U32.unpack_from(data, off)
            off += 4
            if slen == 0 or off + slen > len(data):
                raise ValueError('bad name length')
            names.append(data[off:off + slen - 1].decode())
            off += slen
        spans = []
        for _ in range(3):
            off = _aligned(off, 4)
            (count,) = _U32.unpack_from(data, off)
            off += 4
            if count:
                off = _aligned(off, 8)
                if off + 8 * count > len(data):
                    raise ValueError('sequence runs past the end')
            spans.append((off, count))
            off += 8 * count
    except (struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f'truncated or garbled JointState: {exc}') from None
    # Trailing bytes are ignored, as Fast CDR does: rclpy.serialize_message pads to an estimated size.
    return sec, nsec, frame_id, tuple(names), spans


def decode(data: bytes) -> JointStateFields:
    """CDR bytes -> fields. Raises ``ValueError`` on anything that is not a little-endian JointState."""
    data = bytes(data)
    sec, nsec, frame_id, names, spans = _walk(data)
    arrays = [struct.unpack_from(f'<{count}d', data, off) if count else () for off, count in spans]
    return JointStateFields(sec * 1_000_000_000 + nsec, frame_id, names, *arrays)


def encode(stamp_ns: int, name: Sequence[str], position: Sequence[float] = (),
           velocity: Sequence[float] = (), effort: Sequence[float] = (), frame_id: str = '') -> bytes:
    """Fields -> CDR bytes, identical to what rclpy/Fast DDS put on the wire."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    out = bytearray(_ENCAPSULATION_LE)
    out += _I32_U32.pack(sec, nsec)

    def put_string(text: str):
        out.extend(b'\x00' * ((-(len(out) - 4)) % 4))
        raw = text.encode() + b'\x00'
        out.extend(_U32.pack(len(raw)))
        out.extend(raw)

    put_string(frame_id)
    out.extend(b'\x00' * ((-(len(out) - 4)) % 4))
    out.extend(_U32.pack(len(name)))
    for item in name:
        put_string(item)
    for values in (position, velocity, effort):
        out.extend(b'\x00' * ((-(len(out) - 4)) % 4))
        out.extend(_U32.pack(len(values)))
        if len(values):
            out.extend(b'\x00' * ((-(len(out) - 4)) % 8))
            out.extend(struct.pack(f'<{len(values)}d', *values))
    return bytes(out)


class JointStateBatch(NamedTuple):
    """Many messages of one topic. Shapes: ``stamp_ns`` (T,), ``position``/``velocity``/``effort`` (T, k)
    (rows shorter than the widest padded with NaN); ``name`` from the first message."""
    stamp_ns: np.ndarray
    name: Tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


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
    ``ValueError`` like :func:`decode`."""
    count = len(messages)
    if count == 0:
        empty = np.zeros((0, 0))
        return JointStateBatch(np.zeros(0, dtype=np.int64), (), empty, empty, empty.copy())
    _, _, _, first_name, spans = _walk(bytes(messages[0]))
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
            stamp_ns = stamp[:, 0].astype(np.int64) * 1_000_000_000 + stamp[:, 1].view('<u4').astype(np.int64)
            arrays = [np.ascontiguousarray(table[:, off:off + 8 * n]).view('<f8').reshape(count, n)
                      for off, n in spans]
            return JointStateBatch(stamp_ns, first_name, *arrays)
    decoded = [decode(m) for m in messages]
    return JointStateBatch(np.array([d.stamp_ns for d in decoded], dtype=np.int64), first_name,
                           _padded([d.position for d in decoded]), _padded([d.velocity for d in decoded]),
                           _padded([d.effort for d in decoded]))
