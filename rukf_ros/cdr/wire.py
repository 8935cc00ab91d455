"""XCDR1 little endian as Fast DDS writes it: the encapsulation header, alignment, the error type.

A message is a 4-byte encapsulation header (``00 01 00 00``: CDR, little endian) followed by its fields;
every primitive is aligned to its own size counted from the end of the header; a string is a ``uint32``
length (including the terminating NUL) and the bytes; a sequence is a ``uint32`` count and the items
(an empty sequence carries no padding for its items).
"""
import struct

HEADER = b'\x00\x01\x00\x00'
#: The first two header bytes of a little-endian plain CDR message (the last two are options).
LITTLE_ENDIAN = b'\x00\x01'
U32 = struct.Struct('<I')
#: ``builtin_interfaces/Time``: int32 sec, uint32 nanosec (at offset 4, just after the header).
STAMP = struct.Struct('<iI')
NS_PER_S = 1_000_000_000


class CdrError(ValueError):
    """Bytes that are not the expected message (wrong encapsulation, truncated, garbled); ``str()`` says
    what was wrong, in one line."""


def pad(offset: int, size: int) -> int:
    """Bytes of padding before an item of ``size`` at buffer ``offset`` (offsets include the header)."""
    return (4 - offset) % size


def check_header(data: bytes, minimum: int, what: str) -> None:
    """:class:`CdrError` unless ``data`` is a little-endian CDR message of at least ``minimum`` bytes."""
    if len(data) < minimum:
        raise CdrError(f'{what}: {len(data)} bytes, at least {minimum} expected')
    if data[0:2] != LITTLE_ENDIAN:
        raise CdrError(f'{what}: not a little-endian CDR message (header {bytes(data[0:4]).hex()})')
