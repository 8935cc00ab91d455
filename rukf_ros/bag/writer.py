"""Write a rosbag2 bag: a directory with ``metadata.yaml`` (version 9) and one or more ``.mcap`` files.

Layout and records follow rosbag2 Jazzy's MCAP storage: profile ``ros2``; one schema per type
(encoding ``ros2msg``, name ``pkg/msg/Type``, the concatenated definition); one channel per topic
(encoding ``cdr``, metadata ``offered_qos_profiles`` as a YAML string and ``topic_type_hash``); each
message with ``log_time`` = receive time and ``publish_time`` = send time; files
``<bag name>_<i>.mcap``; at close a ``rosbag2`` metadata record and the summary section.

Durability: messages go into small chunks that are closed and written out every ``flush_interval``
seconds (and whenever a chunk is full), then fsync'ed by a background thread, so a SIGKILL costs at
most the chunk being filled, power loss at most that and the one being synced. ``metadata.yaml`` is
written when the bag opens (topics, zero counts), on every file
split and at close; ``rukf-bag recover`` rebuilds it, and the summaries, from what is on disk.

A write that fails (a full disk) is raised once as the ``OSError`` it was and kept in :attr:`BagWriter.failure`;
later writes raise at once, and :meth:`BagWriter.close` then closes the file as it is (no footer: ``recover``
completes it) instead of failing again.
"""
import os
import struct
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import yaml
from mcap.records import MessageIndex
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from . import metadata as md
from .types import message_definition
from .types import type_hash as jazzy_type_hash

COMPRESSIONS = {'zstd': CompressionType.ZSTD, 'lz4': CompressionType.LZ4, 'none': CompressionType.NONE}
LIBRARY = 'rukf_ros bag writer (rosbag2 Jazzy layout)'
#: The name of the MCAP Metadata record rosbag2 writes at close (its reindexer reads ros_distro and
#: custom_data from it).
ROSBAG2_RECORD = 'rosbag2'


def rosbag2_record(metadata: md.BagMetadata) -> dict[str, str]:
    """The content of the ``rosbag2`` Metadata record: the bag's metadata.yaml section, serialized."""
    return {'serialized_metadata': yaml.safe_dump(metadata.to_yaml()['rosbag2_bagfile_information'],
                                                  sort_keys=False)}


class _BackgroundSync:
    """fsync a file descriptor in a worker thread; requests made while one runs fold into the next."""

    def __init__(self):
        self._cv = threading.Condition()
        self._fd: int | None = None
        self._busy = False
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name='bag-fsync', daemon=True)
        self._thread.start()

    def request(self, fd: int):
        with self._cv:
            self._fd = fd
            self._cv.notify_all()

    def wait(self):
        """Return once no fsync is pending or running."""
        with self._cv:
            while self._fd is not None or self._busy:
                self._cv.wait()

    def stop(self):
        self.wait()
        with self._cv:
            self._stopping = True
            self._cv.notify_all()
        self._thread.join(timeout=5)

    def _run(self):
        while True:
            with self._cv:
                while self._fd is None and not self._stopping:
                    self._cv.wait()
                if self._stopping and self._fd is None:
                    return
                fd, self._fd, self._busy = self._fd, None, True
            try:
                os.fsync(fd)
            except OSError:
                pass   # the file went away (closed after a split); the next request covers the new one
            with self._cv:
                self._busy = False
                self._cv.notify_all()


@dataclass
class _Topic:
    record: md.TopicRecord
    channel_id: int = 0     # in the current file
    sequence: int = 0


#: MCAP stores times as unsigned 64-bit nanoseconds.
_TIME_LIMIT = 1 << 64
#: An MCAP Message record up to its data: opcode 0x05, record length, channel id, sequence, log and publish time.
_MESSAGE_RECORD = struct.Struct('<BQHIQQ')
_MESSAGE_OPCODE = 0x05
#: ``RUKF_BAG_WRITE=mcap``: every message through the mcap library's ``Writer.add_message`` (the path before
#: :class:`_ChunkAppender`; benchmarks/node_cost.py compares the two).
LIBRARY_PATH_VARIABLE = 'RUKF_BAG_WRITE'


class _ChunkAppender:
    """``Writer.add_message`` of the pinned mcap library (1.6) for the chunked writer, written out: one
    ``struct.pack`` for the record header instead of a ``Message`` object and six small writes. The bytes are
    the library's (test/test_bag_format.py compares whole files); the library's private state it updates
    (statistics, the chunk builder and its message indices) is reached by its mangled names, so
    :meth:`bind` returns None when the library does not have them and the writer keeps ``add_message``."""

    def __init__(self, writer: McapWriter):
        self._statistics = writer._Writer__statistics
        self._builder = writer._Writer__chunk_builder
        self._chunk_size = writer._Writer__chunk_size
        self._finalize = writer._Writer__maybe_finalize_chunk
        self._builder.record_writer._buffer     # noqa: B018  (present, or AttributeError)

    @classmethod
    def bind(cls, writer: McapWriter) -> Optional['_ChunkAppender']:
        if os.environ.get(LIBRARY_PATH_VARIABLE) == 'mcap':
            return None
        try:
            appender = cls(writer)
        except AttributeError:
            return None
        return appender if appender._builder is not None else None

    def add(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        stats = self._statistics
        if stats.message_count == 0:
            stats.message_start_time = log_time
        else:
            stats.message_start_time = min(log_time, stats.message_start_time)
        stats.message_end_time = max(log_time, stats.message_end_time)
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        builder = self._builder
        if builder.num_messages == 0:
            builder.message_start_time = log_time
        else:
            builder.message_start_time = min(builder.message_start_time, log_time)
        builder.message_end_time = max(builder.message_end_time, log_time)
        index = builder.message_indices.get(channel_id)
        if not index:
            index = builder.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        buffer = builder.record_writer._buffer
        index.records.append((log_time, buffer.tell()))
        builder.num_messages += 1
        buffer.write(_MESSAGE_RECORD.pack(_MESSAGE_OPCODE, 22 + len(data), channel_id, sequence, log_time,
                                          publish_time))
        buffer.write(data)
        if buffer.tell() > self._chunk_size:
            self._finalize()


class BagWriter:
    """Create a new bag directory and write serialized messages into it.

    :param path: bag directory to create (must not exist, or be empty).
    :param compression: MCAP chunk compression, ``'zstd'``, ``'lz4'`` or ``'none'``.
    :param chunk_size: bytes of messages per chunk before it is closed.
    :param flush_interval: seconds between forced chunk flushes (bounds the loss on a crash); 0 = only
        when chunks fill up.
    :param max_file_size: split to a new ``.mcap`` file past this many bytes (0 = never).
    :param max_file_duration: split when a file spans this many seconds of log time (0 = never).
    :param fsync: fsync the file on every flush (survives power loss, not only a killed process).
    """

    def __init__(self, path, *, compression: str = 'zstd', chunk_size: int = 256 * 1024,
                 flush_interval: float = 0.5, max_file_size: int = 0, max_file_duration: float = 0.0,
                 fsync: bool = True, custom_data: dict[str, str] | None = None, clock=time.monotonic):
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}')
        for name, value in (('chunk_size', chunk_size), ('flush_interval', flush_interval),
                            ('max_file_size', max_file_size), ('max_file_duration', max_file_duration)):
            if value < 0:
                raise ValueError(f'{name} must be >= 0, got {value!r}')
        self.path = Path(path)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise ValueError(f'{self.path} exists already and is not an empty directory')
        self.path.mkdir(parents=True, exist_ok=True)
        self._compression = COMPRESSIONS[compression]
        self._chunk_size = int(chunk_size)
        self._flush_interval = float(flush_interval)
        self._max_file_size = int(max_file_size)
        self._max_file_duration_ns = int(max_file_duration * 1e9)
        self._fsync = fsync
        self._clock = clock
        self._topics: list[_Topic] = []
        self._by_name: dict[str, int] = {}
        self.metadata = md.BagMetadata(custom_data=dict(custom_data or {}))
        self._stream = None
        self._mcap: McapWriter | None = None
        self._appender: _ChunkAppender | None = None
        self._file: md.FileRecord | None = None
        self._schema_ids: dict[str, int] = {}
        self._last_flush = clock()
        self.flushes = 0   # completed flushes: everything written before one is on disk
        self._closed = False
        #: The first write error (``'[Errno 28] No space left on device'``), else None.
        self.failure: str | None = None
        self._syncer = _BackgroundSync()
        self._open_file()

    # -- topics and messages --------------------------------------------------------------------------

    def add_topic(self, name: str, msgtype: str, offered_qos_profiles: Sequence[dict] = (),
                  type_hash: str | None = None) -> int:
        """Register a topic; returns the id to pass to :meth:`write`. ``type_hash`` defaults to the Jazzy
        RIHS01 hash of ``msgtype`` (pass the one the publisher advertised when it is known)."""
        self._check_writable()
        if name in self._by_name:
            raise ValueError(f'topic {name!r} is registered already')
        record = md.TopicRecord(name=name, type=msgtype,
                                type_description_hash=type_hash or jazzy_type_hash(msgtype),
                                offered_qos_profiles=[dict(q) for q in offered_qos_profiles])
        topic = _Topic(record)
        self._topics.append(topic)
        self._by_name[name] = len(self._topics) - 1
        self.metadata.topics.append(record)
        try:
            self._register(topic)
            md.write(self.path, self.metadata)
        except OSError as exc:
            self._fail(exc)
            raise
        return len(self._topics) - 1

    def topic_id(self, name: str) -> int:
        return self._by_name[name]

    def write(self, topic_id: int, log_time_ns: int, data: bytes, publish_time_ns: int | None = None):
        """Append one serialized message (``log_time_ns`` = receive time).

        MCAP times are unsigned 64-bit: a ``log_time_ns`` outside that range is a ``ValueError`` (nothing is
        written); a ``publish_time_ns`` outside it (a sender's clock, not ours to trust) is replaced by the log time.
        """
        self._check_writable()
        try:
            self._write(topic_id, log_time_ns, data, publish_time_ns)
        except OSError as exc:
            self._fail(exc)
            raise

    def _write(self, topic_id: int, log_time_ns: int, data: bytes, publish_time_ns: int | None):
        topic = self._topics[topic_id]
        log_time_ns = int(log_time_ns)
        if not 0 <= log_time_ns < _TIME_LIMIT:
            raise ValueError(f'log time {log_time_ns} ns is outside the MCAP time range [0, 2^64)')
        if publish_time_ns is not None and not 0 <= int(publish_time_ns) < _TIME_LIMIT:
            publish_time_ns = None
        if (self._max_file_duration_ns and self._file.message_count
                and log_time_ns - self._file.starting_time >= self._max_file_duration_ns):
            self._split()
        topic.sequence += 1
        publish_time_ns = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        if self._appender is not None:
            self._appender.add(topic.channel_id, log_time_ns, data, publish_time_ns, topic.sequence & 0xFFFFFFFF)
        else:
            self._mcap.add_message(channel_id=topic.channel_id, log_time=log_time_ns, data=data,
                                   publish_time=publish_time_ns, sequence=topic.sequence & 0xFFFFFFFF)
        topic.record.message_count += 1
        f = self._file
        if f.message_count == 0:
            f.starting_time, f.duration = log_time_ns, 0
        else:
            end = max(f.starting_time + f.duration, log_time_ns)
            f.starting_time = min(f.starting_time, log_time_ns)
            f.duration = end - f.starting_time
        f.message_count += 1
        if self._max_file_size and self._stream.tell() >= self._max_file_size:
            self._split()
        else:
            self.flush_if_due()

    def flush_if_due(self):
        """Flush if ``flush_interval`` has passed since the last flush (call it from a timer too)."""
        if self._flush_interval and not self._closed and self._clock() - self._last_flush >= self._flush_interval:
            self.flush()

    def flush(self):
        """Close the open chunk and hand it to the OS (a killed process loses nothing after this); the
        fsync that makes it survive power loss runs in a background thread, because on a busy disk it
        can stall for 100 ms and more, longer than the publishers' queues last at 1 kHz."""
        self._check_writable()
        try:
            self._mcap.flush()
        except OSError as exc:
            self._fail(exc)
            raise
        if self._fsync:
            self._syncer.request(self._stream.fileno())
        self._last_flush = self._clock()
        self.flushes += 1

    def close(self):
        """Finish the current file (summary section, footer) and write the final metadata.yaml. After a
        write error (:attr:`failure`, raised already) the file is closed as it is and nothing is raised; an
        error while closing is raised."""
        if self._closed:
            return
        self.metadata.custom_data.pop('rukf_ros.state', None)
        if self.failure is None:
            try:
                self._finish_file()
                self._closed = True
                self._syncer.stop()
                md.write(self.path, self.metadata)
                return
            except OSError as exc:
                self._fail(exc)
                self._abandon()
                raise
        self._abandon()

    def _fail(self, exc: OSError) -> None:
        if self.failure is None:
            self.failure = ' '.join(str(exc).split())

    def _abandon(self) -> None:
        """Close after a write error: the file stays as the disk has it (``recover`` completes it)."""
        self._closed = True
        self._syncer.stop()
        try:
            self._stream.close()
        except OSError:     # the buffered rest cannot be written either
            pass

    @property
    def closed(self) -> bool:
        return self._closed

    def message_counts(self) -> dict[str, int]:
        return {t.record.name: t.record.message_count for t in self._topics}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- files ----------------------------------------------------------------------------------------

    def _check_open(self):
        if self._closed:
            raise ValueError(f'bag {self.path} is closed')

    def _check_writable(self):
        self._check_open()
        if self.failure is not None:
            raise OSError(f'bag {self.path} is not written since an error: {self.failure}')

    def _open_file(self):
        name = f'{self.path.name}_{len(self.metadata.files)}.mcap'
        self._stream = open(self.path / name, 'xb')
        self._mcap = McapWriter(self._stream, chunk_size=self._chunk_size, compression=self._compression)
        self._mcap.start(profile='ros2', library=LIBRARY)
        self._appender = _ChunkAppender.bind(self._mcap)
        self._file = md.FileRecord(path=name)
        self.metadata.files.append(self._file)
        self.metadata.custom_data['rukf_ros.state'] = 'recording'
        self._schema_ids = {}
        for topic in self._topics:
            self._register(topic)
        md.write(self.path, self.metadata)
        self._stream.flush()
        self._last_flush = self._clock()

    def _register(self, topic: _Topic):
        rec = topic.record
        if rec.type not in self._schema_ids:
            self._schema_ids[rec.type] = self._mcap.register_schema(
                name=rec.type, encoding='ros2msg', data=message_definition(rec.type).encode())
        qos_text = yaml.safe_dump(rec.offered_qos_profiles, sort_keys=False) if rec.offered_qos_profiles else ''
        topic.channel_id = self._mcap.register_channel(
            topic=rec.name, message_encoding=rec.serialization_format, schema_id=self._schema_ids[rec.type],
            metadata={'offered_qos_profiles': qos_text, 'topic_type_hash': rec.type_description_hash})

    def _finish_file(self):
        self._syncer.wait()   # no background fsync may touch the file once it is closed
        self._mcap.add_metadata(ROSBAG2_RECORD, rosbag2_record(self.metadata))
        self._mcap.finish()
        self._stream.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())
        self._stream.close()

    def _split(self):
        self._finish_file()
        self._open_file()
