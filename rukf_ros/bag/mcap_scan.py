"""A forward scanner over the records of an MCAP file that survives truncation.

Why our own: after a SIGKILL or power loss the file has no summary section and no footer, and may end in
the middle of a record; both the ``mcap`` and ``rosbags`` readers then refuse the whole file. This
scanner walks the data section record by record (MCAP spec: ``opcode u8, length u64, body``), opens
chunks (none/lz4/zstd, checking the uncompressed CRC), and stops at the first record that is cut off
or fails its check, reporting where. It is also the fast path of :class:`rukf_ros.bag.reader.BagReader`
(messages in file order, which is the recorder's receive order).
"""
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Iterator, Optional, Tuple

from .errors import BagError

MAGIC = b'\x89MCAP0\r\n'

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_DATA_END = 0x0F

_OP_LEN = struct.Struct('<BQ')
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_MESSAGE_HEAD = struct.Struct('<HIQQ')
_CHUNK_HEAD = struct.Struct('<QQQI')


@dataclass(frozen=True)
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: Dict[str, str]


@dataclass
class ScanState:
    """What a finished scan found. ``complete`` means a data-end record, footer and closing magic were
    all present; otherwise ``problem`` says why the scan stopped and ``good_until`` where the last intact
    record ended."""
    schemas: Dict[int, Schema] = field(default_factory=dict)
    channels: Dict[int, Channel] = field(default_factory=dict)
    complete: bool = False
    problem: Optional[str] = None
    good_until: int = 0
    chunks: int = 0
    messages: int = 0


class _Cut(Exception):
    """A record does not fit in the bytes that are left (truncation) or fails its checks."""


def _string(buf, off: int) -> Tuple[str, int]:
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    if off + n > len(buf):
        raise _Cut('string runs past the record')
    return bytes(buf[off:off + n]).decode(), off + n


def _schema(body) -> Schema:
    (sid,) = _U16.unpack_from(body, 0)
    name, off = _string(body, 2)
    encoding, off = _string(body, off)
    (n,) = _U32.unpack_from(body, off)
    return Schema(sid, name, encoding, bytes(body[off + 4:off + 4 + n]))


def _channel(body) -> Channel:
    cid, schema_id = struct.unpack_from('<HH', body, 0)
    topic, off = _string(body, 4)
    encoding, off = _string(body, off)
    (size,) = _U32.unpack_from(body, off)
    off += 4
    end = off + size
    metadata = {}
    while off < end:
        key, off = _string(body, off)
        value, off = _string(body, off)
        metadata[key] = value
    return Channel(cid, schema_id, topic, encoding, metadata)


def _decompress(compression: str, data, size: int) -> bytes:
    if compression == '':
        return bytes(data)
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(bytes(data))
    raise _Cut(f'unsupported chunk compression {compression!r}')


class McapScanner:
    """Iterate over one MCAP file's messages in file order.

    ``strict=True`` turns truncation or corruption into a :class:`BagError`; ``strict=False`` (recovery)
    stops quietly at the last intact record and leaves the reason in :attr:`state`.
    """

    def __init__(self, path, *, strict: bool = True, check_crc: bool = True):
        self.path = Path(path)
        self.strict = strict
        self.check_crc = check_crc
        self.state = ScanState()

    def _fail(self, problem: str, good_until: int):
        self.state.problem = problem
        self.state.good_until = good_until
        if self.strict:
            raise BagError(self.path, problem)

    def _records(self, buf, start: int, end: int, *, in_chunk: bool):
        """Yield ``(opcode, body memoryview, record end)``; raise :class:`_Cut` on a cut-off record."""
        off = start
        while off < end:
            if off + 9 > end:
                raise _Cut(f'record header cut off at byte {off}')
            opcode, length = _OP_LEN.unpack_from(buf, off)
            body_end = off + 9 + length
            if body_end > end:
                raise _Cut(f'record (opcode 0x{opcode:02x}) at byte {off} is cut off'
                           + (' inside a chunk' if in_chunk else ''))
            yield opcode, buf[off + 9:body_end], body_end
            off = body_end

    def messages(self, channel_ids=None) -> Iterator[Tuple[Channel, int, int, memoryview]]:
        """Yield ``(channel, log_time_ns, publish_time_ns, data)``; ``data`` is valid until the next
        item (copy it with ``bytes()`` to keep it). ``channel_ids`` restricts the output."""
        try:
            data = self.path.read_bytes()  # whole file: simple, and a truncated tail is just shorter
        except OSError as exc:
            raise BagError(self.path, f'cannot read: {exc.strerror}') from None
        if len(data) < len(MAGIC):
            self._fail('empty or shorter than the MCAP magic', 0)
            return
        yield from self._scan(memoryview(data), channel_ids)

    def _scan(self, buf, channel_ids):
        state = self.state
        if bytes(buf[:8]) != MAGIC:
            self._fail('not an MCAP file (bad magic)', 0)
            return
        state.good_until = 8
        records = self._records(buf, 8, len(buf), in_chunk=False)
        while True:
            try:
                opcode, body, rec_end = next(records)
            except StopIteration:
                self._fail('ends without a footer (recording was not closed; run `rukf-bag recover`)',
                           state.good_until)
                return
            except (_Cut, struct.error) as exc:
                self._fail(f'truncated: {exc}', state.good_until)
                return
            try:
                if opcode == OP_CHUNK:
                    yield from self._chunk(body, channel_ids)
                    state.chunks += 1
                elif opcode == OP_MESSAGE:
                    item = self._message(body, channel_ids)
                    if item is not None:
                        yield item
                elif opcode == OP_SCHEMA:
                    schema = _schema(body)
                    state.schemas[schema.id] = schema
                elif opcode == OP_CHANNEL:
                    channel = _channel(body)
                    state.channels[channel.id] = channel
                elif opcode in (OP_DATA_END, OP_FOOTER):
                    state.good_until = rec_end
                    # the summary and footer follow; only the closing magic proves the file is whole
                    state.complete = bytes(buf[-8:]) == MAGIC
                    if not state.complete:
                        self._fail('summary section cut off (no closing magic)', state.good_until)
                    return
            except (_Cut, struct.error, UnicodeDecodeError) as exc:
                self._fail(f'corrupted record (opcode 0x{opcode:02x}) before byte {rec_end}: {exc}',
                           state.good_until)
                return
            state.good_until = rec_end

    def _message(self, body, channel_ids):
        cid, _seq, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body, 0)
        channel = self.state.channels.get(cid)
        if channel is None:
            raise _Cut(f'message on unknown channel {cid}')
        self.state.messages += 1
        if channel_ids is not None and cid not in channel_ids:
            return None
        return channel, log_time, publish_time, body[_MESSAGE_HEAD.size:]

    def _chunk(self, body, channel_ids):
        _start, _end, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
        compression, off = _string(body, _CHUNK_HEAD.size)
        (length,) = _U64.unpack_from(body, off)
        off += 8
        if off + length > len(body):
            raise _Cut('chunk records run past the chunk')
        try:
            raw = _decompress(compression, body[off:off + length], size)
        except _Cut:
            raise
        except Exception as exc:  # lz4/zstd raise their own error types
            raise _Cut(f'chunk does not decompress ({exc})') from None
        if len(raw) != size:
            raise _Cut(f'chunk holds {len(raw)} bytes, header says {size}')
        if self.check_crc and crc and zlib.crc32(raw) != crc:
            raise _Cut('chunk CRC mismatch')
        # Parse the whole chunk before yielding anything, so a chunk is delivered entirely or not at all.
        view = memoryview(raw)
        items = []
        for opcode, rec, _ in self._records(view, 0, len(view), in_chunk=True):
            if opcode == OP_MESSAGE:
                item = self._message(rec, channel_ids)
                if item is not None:
                    items.append(item)
            elif opcode == OP_SCHEMA:
                schema = _schema(rec)
                self.state.schemas[schema.id] = schema
            elif opcode == OP_CHANNEL:
                channel = _channel(rec)
                self.state.channels[channel.id] = channel
        yield from items
