"""Read a rosbag2 MCAP bag written by the recorder (or by rosbag2 itself).

:class:`BagReader` validates ``metadata.yaml`` the way Jazzy does, checks that every listed file exists
and that its channels agree with the metadata, and streams messages in file order (the recorder's
receive order) through :class:`~rukf_ros.bag.mcap_scan.McapScanner`. :meth:`BagReader.joint_states`
turns JointState topics into numpy arrays with the fast codec, the path ``replay`` and ``plot`` use.
Every problem is a :class:`BagError` naming the file.
"""
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from rukf_ros.cdr import joint_state as joint_state_cdr

from . import metadata as md
from .errors import BagError
from .mcap_scan import McapScanner
from .paths import check_regular
from .types import JOINT_STATE


@dataclass
class JointStateSeries:
    """One JointState topic as arrays. Shapes: ``stamp``/``log_time`` (T,) in seconds; ``position``,
    ``velocity``, ``effort`` (T, k) with k the widest message (shorter rows padded with NaN); ``name``
    the joint names of the first message; ``stamp_ns``/``log_time_ns`` the exact int64 times;
    ``order`` (T,) each message's position in file order among the topics read together (to interleave
    them as they were received)."""
    topic: str
    name: tuple[str, ...]
    stamp: np.ndarray
    log_time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    stamp_ns: np.ndarray
    log_time_ns: np.ndarray
    order: np.ndarray

    def __len__(self):
        return len(self.stamp)

    def column(self, field: str, joint: str) -> np.ndarray:
        """Values of ``field`` ('position'|'velocity'|'effort') for the joint named ``joint``."""
        if joint not in self.name:
            raise KeyError(f'{self.topic} has no joint {joint!r} (names: {", ".join(self.name)})')
        return getattr(self, field)[:, self.name.index(joint)]


def series_from_messages(topic: str, messages: Sequence[bytes], log_times_ns: Sequence[int],
                         order: Sequence[int] | None = None) -> JointStateSeries:
    """JointState CDR messages -> :class:`JointStateSeries` (``ValueError`` if one does not decode)."""
    batch = joint_state_cdr.decode_batch(messages)
    log_ns = np.array(log_times_ns, dtype=np.int64)
    return JointStateSeries(topic=topic, name=batch.name, stamp=batch.stamp_ns * 1e-9, log_time=log_ns * 1e-9,
                            position=batch.position, velocity=batch.velocity, effort=batch.effort,
                            stamp_ns=batch.stamp_ns, log_time_ns=log_ns,
                            order=np.arange(len(log_ns)) if order is None else np.asarray(order, dtype=np.int64))


def _qos_key(profiles) -> list | None:
    """Offered QoS profiles in one normal form (policy names, durations as pairs) to compare them, the
    way rosbag2 readers normalise them; None if they are not a list of maps."""
    if not isinstance(profiles, list) or not all(isinstance(q, dict) for q in profiles):
        return None
    out = []
    for qos in profiles:
        item = []
        for policy, names in md.POLICY_NAMES.items():
            value = qos.get(policy)
            if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < len(names):
                value = names[value]
            item.append(value.lower() if isinstance(value, str) and value.lower() in names else 'unknown')
        durations = [qos.get(key) for key in md.QOS_DURATIONS]
        item += [qos.get('depth'), qos.get('avoid_ros_namespace_conventions')]
        item += [(d.get('sec'), d.get('nsec')) if isinstance(d, dict) else d for d in durations]
        out.append(tuple(item))
    return out


class BagReader:
    """Open a bag directory (the one holding ``metadata.yaml``)."""

    def __init__(self, path):
        self.path = Path(path)
        self.metadata = md.load(self.path)
        self.metadata_path = self.path / md.METADATA_FILE
        if self.metadata.storage_identifier != 'mcap':
            raise BagError(self.metadata_path,
                           f'storage {self.metadata.storage_identifier!r} is not supported (only mcap)')
        if not self.metadata.files:
            raise BagError(self.metadata_path, 'lists no storage files')
        for f in self.metadata.files:
            if not os.path.lexists(self.path / f.path):
                raise BagError(self.path / f.path, 'listed in metadata.yaml but missing')
            check_regular(self.path / f.path)

    @property
    def topics(self) -> list[md.TopicRecord]:
        return self.metadata.topics

    @property
    def files(self) -> list[Path]:
        return [self.path / f.path for f in self.metadata.files]

    def require(self, topic: str, msgtype: str = JOINT_STATE) -> md.TopicRecord:
        """The topic's record; a :class:`BagError` if it is absent or of another type."""
        record = self.metadata.topic(topic)
        if record is None:
            have = ', '.join(t.name for t in self.topics) or 'none'
            raise BagError(self.path, f'no topic {topic} (topics: {have})')
        if record.type != msgtype:
            raise BagError(self.path, f'topic {topic} has type {record.type}, expected {msgtype}')
        return record

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, memoryview]]:
        """Yield ``(topic, log_time_ns, data)`` in file order; ``data`` is valid until the next item."""
        for path in self.files:
            yield from self.file_messages(path, topics)

    def file_messages(self, path: Path, topics: Iterable[str] | None = None
                      ) -> Iterator[tuple[str, int, memoryview]]:
        """:meth:`messages` of one of :attr:`files`."""
        wanted = None if topics is None else set(topics)
        types = {t.name: t.type for t in self.topics}
        scanner = McapScanner(path, strict=True)
        checked = set()
        for channel, log_time, _, data in scanner.messages():
            if channel.id not in checked:
                self._check_channel(path, scanner, channel, types)
                checked.add(channel.id)
            if wanted is None or channel.topic in wanted:
                yield channel.topic, log_time, data

    def _check_channel(self, path, scanner, channel, types):
        """The file's channel must match metadata.yaml in what rosbag2 readers match topics by (topic,
        type, serialization format, offered QoS profiles): rosbags silently skips a topic that does not."""
        if channel.topic not in types:
            raise BagError(path, f'holds topic {channel.topic} that metadata.yaml does not list '
                                 f'(run `rukf-bag recover`)')
        schema = scanner.state.schemas.get(channel.schema_id)
        stored = schema.name if schema else '<no schema>'
        if stored != types[channel.topic]:
            raise BagError(path, f'topic {channel.topic} has type {stored} in the file but '
                                 f'{types[channel.topic]} in metadata.yaml')
        record = self.metadata.topic(channel.topic)
        if channel.message_encoding != record.serialization_format:
            raise BagError(path, f'topic {channel.topic} has serialization format {channel.message_encoding!r} '
                                 f'in the file but {record.serialization_format!r} in metadata.yaml '
                                 f'(run `rukf-bag recover` to rebuild metadata.yaml)')
        try:
            offered = yaml.safe_load(channel.metadata.get('offered_qos_profiles') or '') or []
        except yaml.YAMLError:
            offered = None
        if offered is None or _qos_key(offered) != _qos_key(record.offered_qos_profiles):
            raise BagError(path, f'topic {channel.topic} has other offered QoS profiles in the file than in '
                                 f'metadata.yaml (run `rukf-bag recover` to rebuild metadata.yaml)')

    def joint_states(self, topics: Sequence[str]) -> dict[str, JointStateSeries]:
        """Read the given JointState topics in one pass. A message that does not decode is a
        :class:`BagError` (a corrupted bag), not silently dropped."""
        for topic in topics:
            self.require(topic, JOINT_STATE)
        raw = {t: [] for t in topics}
        logs = {t: [] for t in topics}
        order = {t: [] for t in topics}
        for index, (topic, log_time, data) in enumerate(self.messages(topics)):
            raw[topic].append(bytes(data))
            logs[topic].append(log_time)
            order[topic].append(index)
        out = {}
        for topic in topics:
            try:
                out[topic] = series_from_messages(topic, raw[topic], logs[topic], order[topic])
            except ValueError as exc:
                raise BagError(self.path, f'a {topic} message does not decode as JointState: {exc}') from None
        return out
