"""``rosgraph_msgs/Clock``: one ``builtin_interfaces/Time``, 12 bytes on the wire (no padding)."""
import struct

from .wire import HEADER, LITTLE_ENDIAN, NS_PER_S, STAMP, check_header

_CLOCK = struct.Struct('<4siI')


def encode(stamp_ns: int) -> bytes:
    """``Clock`` with ``clock = stamp_ns`` (integer nanoseconds, >= 0)."""
    sec, nanosec = divmod(stamp_ns, NS_PER_S)
    return _CLOCK.pack(HEADER, sec, nanosec)


def decode(data: bytes) -> int:
    """The clock of a serialized ``Clock`` in integer nanoseconds; :class:`~rukf_ros.cdr.wire.CdrError` on
    bytes that are not one."""
    if len(data) < 12 or data[0:2] != LITTLE_ENDIAN:
        check_header(data, 12, 'Clock')     # raises, saying which
    sec, nanosec = STAMP.unpack_from(data, 4)
    return sec * NS_PER_S + nanosec
