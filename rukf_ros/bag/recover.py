"""Rebuild a bag after a crash: ``rukf-bag recover BAG``.

A recorder killed with SIGKILL (or a machine that lost power) leaves ``.mcap`` files without summary
section or footer, possibly ending inside a chunk, and a ``metadata.yaml`` that still has the counts of
when the bag was opened; a disk can also damage bytes anywhere. Recovery salvages every intact chunk
(the writer flushes them at least every ``flush_interval``): past a damaged stretch the scan
resynchronises on the next chunk that passes every check, channels defined in a lost chunk are taken
from the summary when its CRC holds. Each file that is not whole (damaged or cut-off records, a damaged
footer or summary, bytes after the end) is rewritten into a complete MCAP (temporary file, fsync,
atomic rename: interrupted recovery leaves the original), and ``metadata.yaml`` is written from the
salvaged messages, channels and schemas. A rewritten file ends with the ``rosbag2`` Metadata record the
writer adds at close (a killed writer never wrote it), holding the rebuilt metadata. Whole files are only read.
"""
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from . import metadata as md
from .errors import BagError
from .mcap_scan import McapScanner
from .paths import check_directory, check_regular, read_regular
from .types import is_known, type_hash
from .writer import LIBRARY, ROSBAG2_RECORD, rosbag2_record


@dataclass
class FileOutcome:
    path: str
    messages: int
    complete: bool            # the file was whole already
    rewritten: bool
    bytes_dropped: int = 0    # bytes of the data section that held nothing intact
    problem: str | None = None
    damaged_ranges: int = 0


@dataclass
class RecoverReport:
    bag: str
    files: list[FileOutcome] = field(default_factory=list)
    topics: dict[str, int] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(self.topics.values())

    def summary(self) -> str:
        lines = [f'recovered {self.bag}: {self.message_count} messages on {len(self.topics)} topics']
        for f in self.files:
            if f.complete:
                state = 'intact'
            elif f.damaged_ranges:
                places = 'place' if f.damaged_ranges == 1 else 'places'
                state = (f'rewritten, {f.bytes_dropped} damaged bytes skipped in {f.damaged_ranges} {places} '
                         f'(first: {f.problem})')
            else:
                state = f'rewritten ({f.problem})'
            lines.append(f'  {f.path}: {f.messages} messages, {state}')
        return '\n'.join(lines)


def _file_index(name: str) -> int:
    match = re.search(r'_(\d+)\.mcap$', name)
    return int(match.group(1)) if match else 0


def _listed_files(bag: Path) -> list[str]:
    try:
        return [f.path for f in md.load(bag).files]
    except BagError:
        return []


def _old_custom_data(bag: Path) -> dict[str, str]:
    try:
        document = yaml.safe_load(read_regular(bag / md.METADATA_FILE).decode('utf8'))
        data = document['rosbag2_bagfile_information'].get('custom_data') or {}
        return {str(k): str(v) for k, v in data.items() if k != 'rukf_ros.state'}
    except Exception:  # missing or broken metadata is what we are here to fix
        return {}


def recover(bag_dir, *, progress=None) -> RecoverReport:
    """Recover ``bag_dir`` in place (see module docstring). ``progress(done_files, total)`` is called
    per file. Raises :class:`BagError` (without touching anything) when the directory holds no MCAP
    file or a file is not MCAP at all."""
    bag = Path(bag_dir)
    check_directory(bag)
    if os.path.lexists(bag / md.METADATA_FILE):
        check_regular(bag / md.METADATA_FILE)   # a FIFO or a link loop is not ours to replace
    on_disk = {p.name for p in bag.glob('*.mcap')}
    names = [n for n in _listed_files(bag) if n in on_disk]
    names += sorted(on_disk - set(names), key=lambda n: (_file_index(n), n))
    if not names:
        raise BagError(bag, 'holds no .mcap file to recover from')

    # Pass 1, read only: scan every file, so that a hopeless one stops us before anything is written.
    scans = []
    for name in names:
        scanner = McapScanner(bag / name, strict=False)
        kept = [(ch, log, pub, bytes(data)) for ch, log, pub, data in scanner.messages()]
        state = scanner.state
        if state.problem and state.problem.startswith(('not an MCAP file', 'empty or shorter')):
            raise BagError(bag / name, f'cannot be recovered: {state.problem}')
        scans.append((name, scanner, kept))

    # The metadata first: each rewritten file carries it in its rosbag2 record.
    report = RecoverReport(bag=str(bag))
    meta = md.BagMetadata(custom_data=_old_custom_data(bag))
    topics: dict[str, md.TopicRecord] = {}
    for name, scanner, kept in scans:
        state = scanner.state
        record = md.FileRecord(path=name, message_count=len(kept))
        if kept:
            times = [log for _, log, _, _ in kept]
            record.starting_time = min(times)
            record.duration = max(times) - record.starting_time
        meta.files.append(record)
        for channel in state.channels.values():
            if channel.topic not in topics:
                topics[channel.topic] = _topic_record(scanner, channel)
        for channel, _, _, _ in kept:
            topics[channel.topic].message_count += 1
    meta.topics = list(topics.values())
    report.topics = {t.name: t.message_count for t in meta.topics}
    for i, (name, scanner, kept) in enumerate(scans):
        state = scanner.state
        outcome = FileOutcome(path=name, messages=len(kept), complete=state.complete, rewritten=False,
                              problem=state.problem, damaged_ranges=len(state.damage),
                              bytes_dropped=state.bytes_damaged)
        if not state.complete:
            _rewrite(bag / name, scanner, kept, meta)
            outcome.rewritten = True
        report.files.append(outcome)
        if progress:
            progress(i + 1, len(scans))
    md.write(bag, meta)
    return report


def _topic_record(scanner: McapScanner, channel) -> md.TopicRecord:
    schema = scanner.state.schemas.get(channel.schema_id)
    msgtype = schema.name if schema else ''
    try:
        qos = yaml.safe_load(channel.metadata.get('offered_qos_profiles') or '') or []
        if not isinstance(qos, list):
            qos = []
    except yaml.YAMLError:
        qos = []
    digest = channel.metadata.get('topic_type_hash') or (type_hash(msgtype) if is_known(msgtype) else '')
    return md.TopicRecord(name=channel.topic, type=msgtype, type_description_hash=digest,
                          offered_qos_profiles=qos, serialization_format=channel.message_encoding)


def _rewrite(path: Path, scanner: McapScanner, kept, meta: md.BagMetadata):
    """Write the salvaged records as a complete MCAP next to ``path``, then atomically replace it."""
    tmp = path.with_name(path.name + '.recovering')
    with open(tmp, 'wb') as stream:
        writer = McapWriter(stream, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        writer.start(profile='ros2', library=LIBRARY + ' (recovered)')
        schema_ids = {}
        for sid, schema in sorted(scanner.state.schemas.items()):
            schema_ids[sid] = writer.register_schema(name=schema.name, encoding=schema.encoding,
                                                     data=schema.data)
        channel_ids = {}
        for cid, channel in sorted(scanner.state.channels.items()):
            channel_ids[cid] = writer.register_channel(
                topic=channel.topic, message_encoding=channel.message_encoding,
                schema_id=schema_ids.get(channel.schema_id, 0), metadata=dict(channel.metadata))
        sequence: dict[int, int] = {}
        for channel, log, pub, data in kept:
            sequence[channel.id] = sequence.get(channel.id, 0) + 1
            writer.add_message(channel_id=channel_ids[channel.id], log_time=log, data=data,
                               publish_time=pub, sequence=sequence[channel.id])
        writer.add_metadata(ROSBAG2_RECORD, rosbag2_record(meta))
        writer.finish()
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(tmp, path)
