"""A forward scanner over the records of an MCAP file that checks what the other readers rely on and
survives truncation and damage.

Why our own: after a SIGKILL or power loss the file has no summary section and no footer, and may end in
the middle of a record; both the ``mcap`` and ``rosbags`` readers then refuse the whole file. This
scanner walks the data section record by record (MCAP spec: ``opcode u8, length u64, body``), checks
every record's layout, opens chunks (none/lz4/zstd, checking the uncompressed CRC) and reports where a
record is cut off or fails its check.

A file counts as whole only if its tail is what the indexed readers trust (they read the footer at a
fixed distance from the end and follow the summary to the chunks): closing magic; a footer record of
the right opcode and length; summary and summary-offset positions inside the file; the summary CRC (when
the writer stored one); summary records that parse and tile the section up to the footer; summary
offsets, chunk indexes and metadata indexes that point at records of the right kind and size, chunk
indexes that agree with their chunks' headers; statistics that agree with the messages read.

``strict=True`` (reading) turns the first problem into a :class:`BagError`; it checks the tail before
yielding any message. ``strict=False`` (recovery) skips what is damaged and resynchronises on the next
chunk that passes every check (chunk opcode, plausible lengths, known compression, exact layout, CRC), so
every intact chunk is salvaged; the skipped byte ranges are in :attr:`ScanState.damage`. It is also the
fast path of :class:`rukf_ros.bag.reader.BagReader` (messages in file order, the recorder's receive
order).
"""
import re
import struct
import zlib
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from .errors import BagError
from .paths import read_regular

MAGIC = b'\x89MCAP0\r\n'

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F

PROFILE = 'ros2'
FOOTER_BODY = 20                     # summary_start u64, summary_offset_start u64, summary_crc u32
FOOTER_RECORD = 9 + FOOTER_BODY
DATA_END_RECORD = 9 + 4
COMPRESSIONS = ('', 'lz4', 'zstd')
RECOVER_HINT = 'run `rukf-bag recover`'

_OP_LEN = struct.Struct('<BQ')
_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_MESSAGE_HEAD = struct.Struct('<HIQQ')
_CHUNK_HEAD = struct.Struct('<QQQI')
_FOOTER = struct.Struct('<QQI')
_STATISTICS = struct.Struct('<QHIIIIQQ')
_SUMMARY_OFFSET = struct.Struct('<BQQ')
_CHUNK_INDEX_HEAD = struct.Struct('<QQQQ')
# What a chunk record starts with: opcode 0x06, a length below 2**40, the 28-byte header, then the
# length of the compression name ('' , 'lz4' or 'zstd'). Where resynchronisation looks for chunks.
_CHUNK_CANDIDATE = re.compile(rb'\x06.{5}\x00\x00\x00.{28}[\x00\x03\x04]\x00\x00\x00', re.DOTALL)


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
    metadata: dict[str, str]


@dataclass(frozen=True)
class ChunkIndex:
    start_time: int
    end_time: int
    offset: int
    length: int
    message_index_offsets: dict[int, int]
    message_index_length: int
    compression: str
    compressed_size: int
    uncompressed_size: int


@dataclass(frozen=True)
class Statistics:
    message_count: int
    chunk_count: int
    start_time: int
    end_time: int
    channel_message_counts: dict[int, int]


@dataclass
class Summary:
    """The parsed tail of a file: where the data section ends (``data_end``: the end of the data-end
    record), the footer's fields and the summary records."""
    data_end: int
    footer_start: int
    summary_start: int
    summary_crc: int
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    statistics: Statistics | None = None
    chunk_indexes: list[ChunkIndex] = field(default_factory=list)


@dataclass
class ScanState:
    """What a finished scan found. ``complete`` means the data section, the data-end record, the summary
    and the footer are all intact and agree; otherwise ``problem`` says what was found first.
    ``damage`` lists the byte ranges ``(start, end, problem)`` a recovery scan skipped (a range running
    to the end of the file is a cut-off tail); ``good_until`` is where the last intact record ended."""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    complete: bool = False
    problem: str | None = None
    good_until: int = 0
    chunks: int = 0
    messages: int = 0
    damage: list[tuple[int, int, str]] = field(default_factory=list)
    summary: Summary | None = None
    chunk_offsets: list[int] = field(default_factory=list)
    channel_counts: dict[int, int] = field(default_factory=dict)
    first_time: int | None = None
    last_time: int | None = None

    @property
    def bytes_damaged(self) -> int:
        return sum(end - start for start, end, _ in self.damage)


class _Cut(Exception):
    """A record does not fit in the bytes that are left (truncation) or fails its checks."""


# --- record bodies: each parser checks that the fields fill the body exactly ---------------------------

def _string(buf, off: int, end: int) -> tuple[str, int]:
    if off + 4 > end:
        raise _Cut('string length runs past the record')
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    if off + n > end:
        raise _Cut('string runs past the record')
    return bytes(buf[off:off + n]).decode(), off + n


def _sized(buf, off: int, end: int, prefix=_U32) -> tuple[memoryview, int]:
    if off + prefix.size > end:
        raise _Cut('length prefix runs past the record')
    (n,) = prefix.unpack_from(buf, off)
    off += prefix.size
    if off + n > end:
        raise _Cut('field runs past the record')
    return buf[off:off + n], off + n


def _exact(off: int, end: int, what: str):
    if off != end:
        raise _Cut(f'{what} record has {end - off} unexpected bytes after its fields')


def _header(body) -> str:
    profile, off = _string(body, 0, len(body))
    _library, off = _string(body, off, len(body))
    _exact(off, len(body), 'header')
    return profile


def _schema(body) -> Schema:
    end = len(body)
    if end < 2:
        raise _Cut('schema record too short')
    (sid,) = _U16.unpack_from(body, 0)
    name, off = _string(body, 2, end)
    encoding, off = _string(body, off, end)
    data, off = _sized(body, off, end)
    _exact(off, end, 'schema')
    return Schema(sid, name, encoding, bytes(data))


def _string_map(body, off: int, end: int) -> tuple[dict[str, str], int]:
    raw, after = _sized(body, off, end)
    inner, out = 0, {}
    while inner < len(raw):
        key, inner = _string(raw, inner, len(raw))
        value, inner = _string(raw, inner, len(raw))
        out[key] = value
    return out, after


def _channel(body) -> Channel:
    end = len(body)
    if end < 4:
        raise _Cut('channel record too short')
    cid, schema_id = struct.unpack_from('<HH', body, 0)
    topic, off = _string(body, 4, end)
    encoding, off = _string(body, off, end)
    metadata, off = _string_map(body, off, end)
    _exact(off, end, 'channel')
    return Channel(cid, schema_id, topic, encoding, metadata)


def _message_index(body):
    end = len(body)
    if end < 2:
        raise _Cut('message index record too short')
    entries, off = _sized(body, 2, end)
    if len(entries) % 16:
        raise _Cut('message index entries are not 16 bytes each')
    _exact(off, end, 'message index')


def _metadata(body) -> str:
    name, off = _string(body, 0, len(body))
    _, off = _string_map(body, off, len(body))
    _exact(off, len(body), 'metadata')
    return name


def _attachment(body):
    end = len(body)
    off = 16
    if off > end:
        raise _Cut('attachment record too short')
    _, off = _string(body, off, end)
    _, off = _string(body, off, end)
    _, off = _sized(body, off, end, _U64)
    _exact(off + 4, end, 'attachment')


def _u16_u64_map(body, off: int, end: int) -> tuple[dict[int, int], int]:
    raw, after = _sized(body, off, end)
    if len(raw) % 10:
        raise _Cut('map entries are not 10 bytes each')
    return dict(struct.iter_unpack('<HQ', raw)), after


def _chunk_index(body) -> ChunkIndex:
    end = len(body)
    if end < _CHUNK_INDEX_HEAD.size:
        raise _Cut('chunk index record too short')
    start_time, end_time, offset, length = _CHUNK_INDEX_HEAD.unpack_from(body, 0)
    offsets, off = _u16_u64_map(body, _CHUNK_INDEX_HEAD.size, end)
    if off + 8 > end:
        raise _Cut('chunk index record too short')
    (index_length,) = _U64.unpack_from(body, off)
    compression, off = _string(body, off + 8, end)
    if off + 16 > end:
        raise _Cut('chunk index record too short')
    compressed, uncompressed = struct.unpack_from('<QQ', body, off)
    _exact(off + 16, end, 'chunk index')
    return ChunkIndex(start_time, end_time, offset, length, offsets, index_length, compression, compressed,
                      uncompressed)


def _statistics(body) -> Statistics:
    end = len(body)
    if end < _STATISTICS.size:
        raise _Cut('statistics record too short')
    count, _schemas, _channels, _attachments, _metadata_count, chunks, start, stop = \
        _STATISTICS.unpack_from(body, 0)
    per_channel, off = _u16_u64_map(body, _STATISTICS.size, end)
    _exact(off, end, 'statistics')
    return Statistics(count, chunks, start, stop, per_channel)


def _metadata_index(body) -> tuple[int, int, str]:
    end = len(body)
    if end < 16:
        raise _Cut('metadata index record too short')
    offset, length = struct.unpack_from('<QQ', body, 0)
    name, off = _string(body, 16, end)
    _exact(off, end, 'metadata index')
    return offset, length, name


def _attachment_index(body) -> tuple[int, int]:
    end = len(body)
    if end < 40:
        raise _Cut('attachment index record too short')
    offset, length = struct.unpack_from('<QQ', body, 0)
    _, off = _string(body, 40, end)
    _, off = _string(body, off, end)
    _exact(off, end, 'attachment index')
    return offset, length


def _decompress(compression: str, data, size: int) -> bytes:
    if compression == '':
        return bytes(data)
    if compression == 'zstd':
        import zstandard
        data = bytes(data)
        declared = zstandard.frame_content_size(data)   # -1: not stored in the frame
        if declared not in (-1, size):
            raise _Cut(f'chunk frame holds {declared} bytes, header says {size}')
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(bytes(data))
    raise _Cut(f'unsupported chunk compression {compression!r}')


def _records(buf, start: int, end: int, *, in_chunk: bool):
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


def _record_at(buf, off: int, end: int, opcode: int, what: str) -> tuple[memoryview, int]:
    """The body of the record of kind ``opcode`` that must start at ``off``."""
    if not 0 <= off <= end - 9:
        raise _Cut(f'{what} at byte {off} lies outside the file')
    found, length = _OP_LEN.unpack_from(buf, off)
    if found != opcode:
        raise _Cut(f'{what} at byte {off} is not there (opcode 0x{found:02x})')
    if off + 9 + length > end:
        raise _Cut(f'{what} at byte {off} runs past the end')
    return buf[off + 9:off + 9 + length], off + 9 + length


def _chunk_head(body) -> tuple[int, int, int, int, str, int]:
    """``(start_time, end_time, uncompressed_size, crc, compression, records offset in body)``, the
    records filling the rest of the body exactly."""
    if len(body) < _CHUNK_HEAD.size:
        raise _Cut('chunk record too short')
    start_time, end_time, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
    compression, off = _string(body, _CHUNK_HEAD.size, len(body))
    if compression not in COMPRESSIONS:
        raise _Cut(f'unsupported chunk compression {compression!r}')
    if off + 8 > len(body):
        raise _Cut('chunk record too short')
    (length,) = _U64.unpack_from(body, off)
    off += 8
    if off + length != len(body):
        raise _Cut('chunk records do not fill the chunk record')
    return start_time, end_time, size, crc, compression, off


def read_summary(buf, header_end: int, end: int | None = None, *, check_data: bool = True) -> Summary:
    """Parse and check the tail of a file ending at ``end`` (default: its length) the way the indexed
    readers use it; raise :class:`_Cut` naming the first problem. ``check_data=False`` skips checking
    that the indexes point at matching records of the data section."""
    end = len(buf) if end is None else end
    if end < header_end + DATA_END_RECORD + FOOTER_RECORD + len(MAGIC):
        raise _Cut('too short for a data-end record, footer and closing magic')
    if bytes(buf[end - len(MAGIC):end]) != MAGIC:
        raise _Cut('no closing magic at the end: the footer is damaged or cut off, or bytes follow it')
    footer_start = end - len(MAGIC) - FOOTER_RECORD
    opcode, length = _OP_LEN.unpack_from(buf, footer_start)
    if opcode != OP_FOOTER or length != FOOTER_BODY:
        raise _Cut(f'damaged footer (opcode 0x{opcode:02x}, length {length}; expected 0x02, {FOOTER_BODY})')
    summary_start, offsets_start, crc = _FOOTER.unpack_from(buf, footer_start + 9)
    data_end = summary_start or footer_start
    if not header_end + DATA_END_RECORD <= data_end <= footer_start:
        raise _Cut(f'damaged footer: summary start {summary_start} lies outside the file')
    if offsets_start and not (summary_start and summary_start <= offsets_start <= footer_start):
        raise _Cut(f'damaged footer: summary offset start {offsets_start} lies outside the summary')
    if crc and zlib.crc32(buf[data_end:footer_start + 9 + 16]) != crc:
        raise _Cut('summary CRC mismatch: the summary section or footer is damaged')
    try:
        _record_at(buf, data_end - DATA_END_RECORD, data_end, OP_DATA_END, 'data-end record')
    except _Cut as exc:
        raise _Cut(f'damaged summary start: {exc}') from None
    summary = Summary(data_end=data_end, footer_start=footer_start, summary_start=summary_start,
                      summary_crc=crc)
    try:
        _parse_summary(buf, summary, offsets_start or footer_start, check_data)
    except (_Cut, struct.error, UnicodeDecodeError) as exc:
        raise _Cut(f'damaged summary section: {exc}') from None
    return summary


def _parse_summary(buf, summary: Summary, offsets_start: int, check_data: bool):
    footer_start = summary.footer_start
    starts = {}
    groups = []
    for opcode, body, rec_end in _records(buf, summary.data_end, footer_start, in_chunk=False):
        start = rec_end - len(body) - 9
        starts[start] = opcode
        if (opcode == OP_SUMMARY_OFFSET) != (start >= offsets_start):
            raise _Cut(f'record (opcode 0x{opcode:02x}) at byte {start} is on the wrong side of the '
                       f'summary offsets')
        if opcode == OP_SCHEMA:
            schema = _schema(body)
            summary.schemas[schema.id] = schema
        elif opcode == OP_CHANNEL:
            channel = _channel(body)
            summary.channels[channel.id] = channel
        elif opcode == OP_STATISTICS:
            summary.statistics = _statistics(body)
        elif opcode == OP_CHUNK_INDEX:
            index = _chunk_index(body)
            summary.chunk_indexes.append(_check_chunk_index(buf, index, summary.data_end) if check_data else index)
        elif opcode == OP_METADATA_INDEX:
            offset, length, name = _metadata_index(body)
            if not check_data:
                continue
            meta, _ = _record_at(buf, offset, summary.data_end, OP_METADATA, 'indexed metadata record')
            if len(meta) + 9 != length or _metadata(meta) != name:
                raise _Cut(f'metadata index does not match the metadata record at byte {offset}')
        elif opcode == OP_ATTACHMENT_INDEX:
            offset, length = _attachment_index(body)
            if not check_data:
                continue
            attachment, _ = _record_at(buf, offset, summary.data_end, OP_ATTACHMENT, 'indexed attachment')
            if len(attachment) + 9 != length:
                raise _Cut(f'attachment index does not match the attachment at byte {offset}')
        elif opcode == OP_SUMMARY_OFFSET:
            if len(body) != _SUMMARY_OFFSET.size:
                raise _Cut('summary offset record of the wrong size')
            groups.append(_SUMMARY_OFFSET.unpack_from(body, 0))
        else:
            raise _Cut(f'unexpected record (opcode 0x{opcode:02x}) at byte {start}')
    ends = sorted(starts) + [offsets_start]
    for group_opcode, group_start, group_length in groups:
        group_end = group_start + group_length
        if group_start not in starts or not (group_end in starts or group_end == offsets_start):
            raise _Cut(f'summary offset for opcode 0x{group_opcode:02x} does not point at a record group')
        inside = [s for s in ends[:-1] if group_start <= s < group_end]
        if any(starts[s] != group_opcode for s in inside):
            raise _Cut(f'summary offset group for opcode 0x{group_opcode:02x} holds other records')


def _check_chunk_index(buf, index: ChunkIndex, data_end: int) -> ChunkIndex:
    where = f'chunk index for byte {index.offset}'
    body, chunk_end = _record_at(buf, index.offset, data_end, OP_CHUNK, where)
    if len(body) + 9 != index.length:
        raise _Cut(f'{where}: length {index.length}, the chunk is {len(body) + 9} bytes')
    start_time, end_time, size, _crc, compression, records_at = _chunk_head(body)
    if ((start_time, end_time, size, compression, len(body) - records_at)
            != (index.start_time, index.end_time, index.uncompressed_size, index.compression,
                index.compressed_size)):
        raise _Cut(f'{where} disagrees with the chunk header (times, sizes or compression)')
    index_end = chunk_end + index.message_index_length
    if index_end > data_end:
        raise _Cut(f'{where}: message indexes run past the data section')
    at = chunk_end
    for channel_id, offset in sorted(index.message_index_offsets.items(), key=lambda kv: kv[1]):
        if offset != at:
            raise _Cut(f'{where}: message index of channel {channel_id} is not at byte {offset}')
        entries, at = _record_at(buf, offset, index_end, OP_MESSAGE_INDEX, f'{where}: message index')
        if len(entries) < 2 or _U16.unpack_from(entries, 0)[0] != channel_id:
            raise _Cut(f'{where}: the message index at byte {offset} is not for channel {channel_id}')
    if index.message_index_offsets and at != index_end:
        raise _Cut(f'{where}: message index length {index.message_index_length} does not match')
    return index


class McapScanner:
    """Iterate over one MCAP file's messages in file order.

    ``strict=True`` turns truncation or corruption into a :class:`BagError`; ``strict=False`` (recovery)
    skips damaged records, resynchronises on the next intact chunk and leaves what it found in
    :attr:`state`.
    """

    def __init__(self, path, *, strict: bool = True, check_crc: bool = True):
        self.path = Path(path)
        self.strict = strict
        self.check_crc = check_crc
        self.state = ScanState()

    def _fail(self, problem: str, good_until: int, *, hint: bool = True):
        """Record ``problem``; strict: raise it (with the advice to recover, if ``hint``)."""
        if self.state.problem is None:
            self.state.problem = problem
        self.state.good_until = good_until
        if self.strict:
            raise BagError(self.path, f'{problem} ({RECOVER_HINT})' if hint else problem)

    def messages(self, channel_ids=None) -> Iterator[tuple[Channel, int, int, memoryview]]:
        """Yield ``(channel, log_time_ns, publish_time_ns, data)``; ``data`` is valid until the next
        item (copy it with ``bytes()`` to keep it). ``channel_ids`` restricts the output."""
        data = read_regular(self.path)  # whole file: simple, and a truncated tail is just shorter
        if self.strict:
            yield from self._strict(data, channel_ids)
        else:
            yield from self._salvage(data, channel_ids)

    # -- reading: everything must be intact -----------------------------------------------------------

    def _strict(self, data: bytes, channel_ids):
        buf = memoryview(data)
        header_end = self._start(buf)
        try:
            summary = read_summary(buf, header_end)
        except (_Cut, struct.error, UnicodeDecodeError) as exc:
            # Name the first damage in file order if there is one (a truncated file says where it
            # was cut), the tail's problem otherwise.
            probe = McapScanner(self.path, strict=True, check_crc=self.check_crc)
            for _ in probe._walk(buf, header_end, None, {}):
                pass
            after = probe._tail_after(buf, probe.state.good_until) if probe.state.problem is None else None
            self._fail(after or str(exc), probe.state.good_until)
            return
        self.state.summary = summary
        yield from self._walk(buf, header_end, summary.data_end, channel_ids)
        problem = self._disagreement(summary)
        if problem:
            self._fail(problem, self.state.good_until)
        self.state.complete = True

    def _start(self, buf) -> int:
        """Check magic and header; the offset after the header record."""
        if len(buf) < len(MAGIC):
            self._fail('empty or shorter than the MCAP magic', 0, hint=False)
        if bytes(buf[:8]) != MAGIC:
            self._fail('not an MCAP file (bad magic)', 0, hint=False)
        try:
            body, header_end = _record_at(buf, 8, len(buf), OP_HEADER, 'header record')
            profile = _header(body)
        except (_Cut, struct.error, UnicodeDecodeError) as exc:
            self._fail(f'damaged header: {exc}', 8)
            return 8
        if profile != PROFILE:
            self._fail(f'damaged header: profile {profile!r} is not {PROFILE!r}', 8)
        self.state.good_until = header_end
        return header_end

    @staticmethod
    def _tail_after(buf, data_end: int) -> str | None:
        """'N bytes follow the closing magic' if the summary and footer after an intact data section
        are followed by more bytes (None otherwise)."""
        try:
            for opcode, _, rec_end in _records(buf, data_end, len(buf), in_chunk=False):
                if opcode == OP_FOOTER:
                    extra = len(buf) - rec_end - len(MAGIC)
                    if extra > 0 and bytes(buf[rec_end:rec_end + len(MAGIC)]) == MAGIC:
                        return f'{extra} bytes follow the closing magic at byte {rec_end + len(MAGIC)}'
                    return None
        except (_Cut, struct.error):
            pass
        return None

    def _disagreement(self, summary: Summary) -> str | None:
        """Where the summary disagrees with the data section just read (or None)."""
        state = self.state
        indexed = sorted(index.offset for index in summary.chunk_indexes)
        if summary.chunk_indexes and indexed != state.chunk_offsets:
            return (f'damaged summary: {len(indexed)} chunk indexes for the {len(state.chunk_offsets)} '
                    f'chunks in the file')
        for kind, found, listed in (('schema', state.schemas, summary.schemas),
                                    ('channel', state.channels, summary.channels)):
            for key, record in listed.items():
                if key in found and found[key] != record:
                    return f'damaged summary: {kind} {key} differs from the data section'
        stats = summary.statistics
        if stats is not None:
            counts = {k: v for k, v in state.channel_counts.items() if v}
            listed = {k: v for k, v in stats.channel_message_counts.items() if v}
            times = (stats.start_time, stats.end_time) == (state.first_time, state.last_time)
            if (stats.message_count != state.messages or counts != listed
                    or (state.chunk_offsets and stats.chunk_count != len(state.chunk_offsets))
                    or (state.messages and not times)):
                return (f'damaged summary: statistics say {stats.message_count} messages in '
                        f'{stats.chunk_count} chunks, the file holds {state.messages} in '
                        f'{len(state.chunk_offsets)}')
        return None

    # -- the data section -----------------------------------------------------------------------------

    def _walk(self, buf, start: int, data_end: int | None, channel_ids):
        """Yield the messages of the data section from ``start``. Stops at the data-end record (which
        must end at ``data_end`` when that is known). Strict: the first problem is a BagError.
        Otherwise damaged stretches are recorded in ``state.damage`` and skipped."""
        state = self.state
        n = len(buf)
        off = start
        while True:
            if off >= n:
                self._fail('ends without a footer (recording was not closed)', off)
                return
            try:
                if off + 9 > n:
                    raise _Cut(f'record header cut off at byte {off}')
                opcode, length = _OP_LEN.unpack_from(buf, off)
                rec_end = off + 9 + length
                if rec_end > n:
                    raise _Cut(f'record (opcode 0x{opcode:02x}) at byte {off} is cut off')
                body = buf[off + 9:rec_end]
                if opcode == OP_CHUNK:
                    items = self._chunk(body, channel_ids)
                    state.chunks += 1
                    state.chunk_offsets.append(off)
                    yield from items
                elif opcode == OP_MESSAGE:
                    item = self._message(body, channel_ids)
                    if item is not None:
                        yield item
                elif opcode == OP_MESSAGE_INDEX:
                    _message_index(body)
                elif opcode == OP_SCHEMA:
                    schema = _schema(body)
                    state.schemas[schema.id] = schema
                elif opcode == OP_CHANNEL:
                    channel = _channel(body)
                    state.channels[channel.id] = channel
                elif opcode == OP_METADATA:
                    _metadata(body)
                elif opcode == OP_ATTACHMENT:
                    _attachment(body)
                elif opcode == OP_DATA_END:
                    if length != 4:
                        raise _Cut(f'data-end record at byte {off} has length {length}')
                    if data_end is not None and rec_end != data_end:
                        raise _Cut(f'the data section ends at byte {rec_end}, the footer says {data_end}')
                    state.good_until = rec_end
                    return
                else:
                    raise _Cut(f'unexpected record (opcode 0x{opcode:02x}) at byte {off}')
            except (_Cut, struct.error, UnicodeDecodeError) as exc:
                cut = off + 9 > n or off + 9 + _OP_LEN.unpack_from(buf, off)[1] > n
                problem = (f'truncated: {exc}' if cut else f'corrupted record at byte {off}: {exc}')
                self._fail(problem, state.good_until)
                resume = self._next_chunk(buf, off + 1)
                state.damage.append((off, n if resume is None else resume, problem))
                if resume is None:
                    return
                off = resume
                continue
            state.good_until = rec_end
            off = rec_end

    def _message(self, body, channel_ids):
        if len(body) < _MESSAGE_HEAD.size:
            raise _Cut('message record too short')
        cid, _seq, log_time, publish_time = _MESSAGE_HEAD.unpack_from(body, 0)
        channel = self.state.channels.get(cid)
        if channel is None:
            raise _Cut(f'message on unknown channel {cid}')
        self._count(cid, log_time)
        if channel_ids is not None and cid not in channel_ids:
            return None
        return channel, log_time, publish_time, body[_MESSAGE_HEAD.size:]

    def _count(self, cid: int, log_time: int):
        state = self.state
        state.messages += 1
        state.channel_counts[cid] = state.channel_counts.get(cid, 0) + 1
        if state.first_time is None or log_time < state.first_time:
            state.first_time = log_time
        if state.last_time is None or log_time > state.last_time:
            state.last_time = log_time

    def _open_chunk(self, body) -> tuple[memoryview, int, int]:
        """The checked, uncompressed records of a chunk and the header's start and end times."""
        start_time, end_time, size, crc, compression, off = _chunk_head(body)
        try:
            raw = _decompress(compression, body[off:], size)
        except _Cut:
            raise
        except Exception as exc:  # lz4/zstd raise their own error types
            raise _Cut(f'chunk does not decompress ({exc})') from None
        if len(raw) != size:
            raise _Cut(f'chunk holds {len(raw)} bytes, header says {size}')
        if self.check_crc and crc and zlib.crc32(raw) != crc:
            raise _Cut('chunk CRC mismatch')
        return memoryview(raw), start_time, end_time

    def _chunk(self, body, channel_ids):
        """A chunk's messages, parsed entirely before anything is counted or returned, so a chunk is
        delivered entirely or not at all."""
        view, start_time, end_time = self._open_chunk(body)
        schemas, channels, cids, times, items = {}, {}, [], [], []
        known = lookup = self.state.channels
        head = _MESSAGE_HEAD
        for opcode, rec, _ in _records(view, 0, len(view), in_chunk=True):
            if opcode == OP_MESSAGE:
                if len(rec) < head.size:
                    raise _Cut('message record too short inside a chunk')
                cid, _seq, log_time, publish_time = head.unpack_from(rec, 0)
                channel = lookup.get(cid)
                if channel is None:
                    raise _Cut(f'message on channel {cid}, which no intact record defines')
                cids.append(cid)
                times.append(log_time)
                if channel_ids is None or cid in channel_ids:
                    items.append((channel, log_time, publish_time, rec[head.size:]))
            elif opcode == OP_SCHEMA:
                schema = _schema(rec)
                schemas[schema.id] = schema
            elif opcode == OP_CHANNEL:
                channel = _channel(rec)
                channels[channel.id] = channel
                lookup = {**known, **channels}
            else:
                raise _Cut(f'unexpected record (opcode 0x{opcode:02x}) inside a chunk')
        state = self.state
        if times:
            lo, hi = min(times), max(times)
            if lo < start_time or hi > end_time:
                raise _Cut(f'message log times {lo}..{hi} outside the chunk header times {start_time}..{end_time}')
            state.first_time = lo if state.first_time is None else min(state.first_time, lo)
            state.last_time = hi if state.last_time is None else max(state.last_time, hi)
        state.schemas.update(schemas)
        known.update(channels)
        for cid, count in Counter(cids).items():
            state.channel_counts[cid] = state.channel_counts.get(cid, 0) + count
        state.messages += len(cids)
        return items

    def _next_chunk(self, buf, start: int) -> int | None:
        """Offset of the next chunk at or after ``start`` that passes every check (recovery only)."""
        if self.strict:
            return None
        n = len(buf)
        pos = start
        while True:
            match = _CHUNK_CANDIDATE.search(buf, pos)
            if match is None:
                return None
            at = match.start()
            (length,) = _U64.unpack_from(buf, at + 1)
            if at + 9 + length <= n:
                try:
                    self._open_chunk(buf[at + 9:at + 9 + length])
                    return at
                except (_Cut, struct.error, UnicodeDecodeError):
                    pass
            pos = at + 1

    # -- recovery: salvage what is intact --------------------------------------------------------------

    def _salvage(self, data: bytes, channel_ids):
        state = self.state
        buf = memoryview(data)
        start = 8
        if len(buf) < len(MAGIC) or bytes(buf[:8]) != MAGIC:
            first = self._next_chunk(buf, 0)
            if first is None:
                state.problem = ('empty or shorter than the MCAP magic' if len(buf) < len(MAGIC)
                                 else 'not an MCAP file (bad magic)')
                return
            state.problem = 'bad magic'
            state.damage.append((0, first, 'bad magic'))
            start = first
        else:
            try:
                body, header_end = _record_at(buf, 8, len(buf), OP_HEADER, 'header record')
                if _header(body) != PROFILE:
                    raise _Cut(f'profile is not {PROFILE!r}')
                start = header_end
            except (_Cut, struct.error, UnicodeDecodeError) as exc:
                first = self._next_chunk(buf, 8)
                state.problem = f'damaged header: {exc}'
                state.damage.append((8, len(buf) if first is None else first, state.problem))
                if first is None:
                    return
                start = first
        summary = self._trusted_summary(data, start)
        if summary is not None:
            # channels defined in a chunk that is lost are still known from the summary
            state.schemas.update(summary.schemas)
            state.channels.update(summary.channels)
        state.good_until = start
        yield from self._walk(buf, start, None, channel_ids)
        if state.problem is None:
            try:
                tail = read_summary(buf, start)
                if tail.data_end != state.good_until:
                    raise _Cut('the summary does not start after the data section')
                state.problem = self._disagreement(tail)
            except (_Cut, struct.error, UnicodeDecodeError) as exc:
                state.problem = self._tail_after(buf, state.good_until) or str(exc)
        state.complete = state.problem is None and not state.damage

    @staticmethod
    def _trusted_summary(data: bytes, header_end: int) -> Summary | None:
        """A summary whose CRC checks, at the end of the file or before bytes appended after it."""
        end = len(data)
        for _ in range(4):
            try:
                summary = read_summary(memoryview(data), header_end, end, check_data=False)
                if summary.summary_crc:
                    return summary
            except (_Cut, struct.error, UnicodeDecodeError):
                pass
            end = data.rfind(MAGIC, 0, end - 1) + len(MAGIC)
            if end <= len(MAGIC):
                return None
        return None
