"""rosbag2 ``metadata.yaml``, version 9 (ROS 2 Jazzy): model, writer and the checks Jazzy's reader applies.

Jazzy's rosbag2_storage decodes version 9 as follows (yaml.hpp / qos.cpp): the top-level keys
``version, storage_identifier, duration.nanoseconds, starting_time.nanoseconds_since_epoch,
message_count, topics_with_message_count, relative_file_paths, compression_format, compression_mode,
files, custom_data, ros_distro`` must exist; each topic has ``name, type, serialization_format,
offered_qos_profiles`` (a YAML *list* of QoS maps since version 9, enum policies as lower-case names)
and ``type_description_hash``; each QoS map has ``history, depth, reliability, durability, deadline,
lifespan, liveliness, liveliness_lease_duration, avoid_ros_namespace_conventions`` with durations as
``{sec, nsec}``. :func:`validate` enforces exactly that (plus non-negative counts), so a bag that passes
it opens in ``ros2 bag info`` on Jazzy.
"""
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import BagError
from .paths import check_directory, read_regular

VERSION = 9
ROS_DISTRO = 'jazzy'
METADATA_FILE = 'metadata.yaml'

# RMW_DURATION_INFINITE as rosbag2 Jazzy writes it
INFINITE_DURATION = {'sec': 9223372036, 'nsec': 854775807}

POLICY_NAMES = {
    'history': ('system_default', 'keep_last', 'keep_all', 'unknown'),
    'reliability': ('system_default', 'reliable', 'best_effort', 'unknown', 'best_available'),
    'durability': ('system_default', 'transient_local', 'volatile', 'unknown', 'best_available'),
    'liveliness': ('system_default', 'automatic', 'manual_by_topic', 'unknown', 'best_available'),
}
QOS_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')
QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan', 'liveliness',
            'liveliness_lease_duration', 'avoid_ros_namespace_conventions')
TOP_KEYS = ('version', 'storage_identifier', 'duration', 'starting_time', 'message_count',
            'topics_with_message_count', 'relative_file_paths', 'compression_format', 'compression_mode',
            'files', 'custom_data', 'ros_distro')


def qos_profile(reliability: str = 'reliable', durability: str = 'volatile', history: str = 'keep_last',
                depth: int = 10, liveliness: str = 'automatic', deadline=None, lifespan=None,
                liveliness_lease_duration=None, avoid_ros_namespace_conventions: bool = False) -> dict:
    """One offered QoS profile as a version-9 map; durations are ``{sec, nsec}`` (None = infinite)."""
    profile = {
        'history': history, 'depth': int(depth), 'reliability': reliability, 'durability': durability,
        'deadline': dict(deadline or INFINITE_DURATION), 'lifespan': dict(lifespan or INFINITE_DURATION),
        'liveliness': liveliness,
        'liveliness_lease_duration': dict(liveliness_lease_duration or INFINITE_DURATION),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }
    problems = _qos_problems(profile, 'qos')
    if problems:
        raise ValueError(problems[0])
    return profile


@dataclass
class TopicRecord:
    """One ``topics_with_message_count`` entry."""
    name: str
    type: str
    type_description_hash: str
    offered_qos_profiles: list[dict] = field(default_factory=list)
    serialization_format: str = 'cdr'
    message_count: int = 0

    def to_yaml(self) -> dict:
        return {'topic_metadata': {'name': self.name, 'type': self.type,
                                   'serialization_format': self.serialization_format,
                                   'offered_qos_profiles': [dict(q) for q in self.offered_qos_profiles],
                                   'type_description_hash': self.type_description_hash},
                'message_count': int(self.message_count)}


@dataclass
class FileRecord:
    """One ``files`` entry (times in ns)."""
    path: str
    starting_time: int = 0
    duration: int = 0
    message_count: int = 0

    def to_yaml(self) -> dict:
        return {'path': self.path, 'starting_time': {'nanoseconds_since_epoch': int(self.starting_time)},
                'duration': {'nanoseconds': int(self.duration)}, 'message_count': int(self.message_count)}


@dataclass
class BagMetadata:
    """The content of ``metadata.yaml``. Bag-wide times and counts derive from ``files``."""
    topics: list[TopicRecord] = field(default_factory=list)
    files: list[FileRecord] = field(default_factory=list)
    storage_identifier: str = 'mcap'
    compression_format: str = ''
    compression_mode: str = ''
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = ROS_DISTRO
    version: int = VERSION
    #: The bag-wide ``message_count`` a loaded file states (written files derive it from ``files``).
    stated_message_count: int | None = field(default=None, compare=False)

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self.files)

    @property
    def starting_time(self) -> int:
        used = [f for f in self.files if f.message_count]
        return min((f.starting_time for f in used), default=0)

    @property
    def end_time(self) -> int:
        used = [f for f in self.files if f.message_count]
        return max((f.starting_time + f.duration for f in used), default=0)

    @property
    def duration(self) -> int:
        return max(0, self.end_time - self.starting_time)

    def topic(self, name: str) -> TopicRecord | None:
        return next((t for t in self.topics if t.name == name), None)

    def to_yaml(self) -> dict:
        return {'rosbag2_bagfile_information': {
            'version': self.version,
            'storage_identifier': self.storage_identifier,
            'duration': {'nanoseconds': self.duration},
            'starting_time': {'nanoseconds_since_epoch': self.starting_time},
            'message_count': self.message_count,
            'topics_with_message_count': [t.to_yaml() for t in self.topics],
            'compression_format': self.compression_format,
            'compression_mode': self.compression_mode,
            'relative_file_paths': [f.path for f in self.files],
            'files': [f.to_yaml() for f in self.files],
            'custom_data': dict(self.custom_data),
            'ros_distro': self.ros_distro,
        }}


def write(bag_dir, metadata: BagMetadata) -> Path:
    """Write ``<bag_dir>/metadata.yaml`` atomically (temp file + fsync + rename): a crash leaves either
    the old or the new file, never half of one."""
    path = Path(bag_dir) / METADATA_FILE
    tmp = path.with_name(METADATA_FILE + '.tmp')
    text = yaml.safe_dump(metadata.to_yaml(), sort_keys=False, default_flow_style=False)
    try:
        with open(tmp, 'w', encoding='utf8') as out:
            out.write(text)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, path)
    except OSError:      # a full disk: leave the old file, not a partial temporary one
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


# --- reading and validation -------------------------------------------------------------------------

def _is_uint(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _qos_problems(qos, where: str) -> list[str]:
    if not isinstance(qos, dict):
        return [f'{where} is not a map']
    problems = [f'{where} lacks {key!r}' for key in QOS_KEYS if key not in qos]
    if problems:
        return problems
    for policy, names in POLICY_NAMES.items():
        value = qos[policy]
        if not (isinstance(value, str) and value in names) and not (policy == 'history' and _is_uint(value)):
            problems.append(f'{where}.{policy} is {value!r}, expected one of {", ".join(names)}')
    if not _is_uint(qos['depth']):
        problems.append(f'{where}.depth is {qos["depth"]!r}, expected an unsigned integer')
    for key in QOS_DURATIONS:
        value = qos[key]
        if not (isinstance(value, dict) and _is_uint(value.get('sec')) and _is_uint(value.get('nsec'))):
            problems.append(f'{where}.{key} is {value!r}, expected {{sec, nsec}} unsigned integers')
    if not isinstance(qos['avoid_ros_namespace_conventions'], bool):
        problems.append(f'{where}.avoid_ros_namespace_conventions is not a boolean')
    return problems


def validate(document) -> list[str]:
    """Problems that would make Jazzy's rosbag2 reject this parsed metadata.yaml (empty if none)."""
    if not isinstance(document, dict) or 'rosbag2_bagfile_information' not in document:
        return ["no 'rosbag2_bagfile_information' section"]
    info = document['rosbag2_bagfile_information']
    if not isinstance(info, dict):
        return ["'rosbag2_bagfile_information' is not a map"]
    problems = [f'missing key {key!r}' for key in TOP_KEYS if key not in info]
    if problems:
        return problems
    if info['version'] != VERSION:
        problems.append(f"version is {info['version']!r}, this tool reads version {VERSION}")
    for key in ('storage_identifier', 'compression_format', 'compression_mode', 'ros_distro'):
        if not isinstance(info[key], str):
            problems.append(f'{key} is not a string')
    if not (isinstance(info['duration'], dict) and _is_uint(info['duration'].get('nanoseconds'))):
        problems.append('duration.nanoseconds is not an unsigned integer')
    if not (isinstance(info['starting_time'], dict)
            and _is_uint(info['starting_time'].get('nanoseconds_since_epoch'))):
        problems.append('starting_time.nanoseconds_since_epoch is not an unsigned integer')
    if not _is_uint(info['message_count']):
        problems.append('message_count is not an unsigned integer')
    if info['custom_data'] is not None and not isinstance(info['custom_data'], dict):
        problems.append('custom_data is not a map')
    paths = info['relative_file_paths']
    if not (isinstance(paths, list) and all(isinstance(p, str) for p in paths)):
        problems.append('relative_file_paths is not a list of strings')
    files = info['files']
    if not isinstance(files, list):
        problems.append('files is not a list')
    else:
        for i, entry in enumerate(files):
            if not (isinstance(entry, dict) and isinstance(entry.get('path'), str)
                    and _is_uint(entry.get('message_count'))
                    and isinstance(entry.get('starting_time'), dict)
                    and _is_uint(entry['starting_time'].get('nanoseconds_since_epoch'))
                    and isinstance(entry.get('duration'), dict)
                    and _is_uint(entry['duration'].get('nanoseconds'))):
                problems.append(f'files[{i}] lacks path/starting_time/duration/message_count')
    topics = info['topics_with_message_count']
    if not isinstance(topics, list):
        return problems + ['topics_with_message_count is not a list']
    for i, entry in enumerate(topics):
        where = f'topics_with_message_count[{i}]'
        if not isinstance(entry, dict) or not isinstance(entry.get('topic_metadata'), dict):
            problems.append(f'{where} lacks topic_metadata')
            continue
        if not _is_uint(entry.get('message_count')):
            problems.append(f'{where}.message_count is not an unsigned integer')
        meta = entry['topic_metadata']
        for key in ('name', 'type', 'serialization_format', 'type_description_hash'):
            if not isinstance(meta.get(key), str):
                problems.append(f'{where}.topic_metadata.{key} is missing or not a string')
        qos_list = meta.get('offered_qos_profiles')
        if not isinstance(qos_list, list):
            problems.append(f'{where}.topic_metadata.offered_qos_profiles is not a list (version 9)')
        else:
            for j, qos in enumerate(qos_list):
                problems += _qos_problems(qos, f'{where}.offered_qos_profiles[{j}]')
    return problems


def load(bag_dir) -> BagMetadata:
    """Read and validate ``<bag_dir>/metadata.yaml``; any problem is a :class:`BagError` naming the file."""
    path = Path(bag_dir) / METADATA_FILE
    check_directory(bag_dir)
    if not os.path.lexists(path):
        raise BagError(path, 'missing (run `rukf-bag recover` to rebuild it from the .mcap files)')
    try:
        document = yaml.safe_load(read_regular(path).decode('utf8'))
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise BagError(path, f'not valid YAML ({type(exc).__name__})') from None
    problems = validate(document)
    if problems:
        more = f' (and {len(problems) - 1} more)' if len(problems) > 1 else ''
        raise BagError(path, f'malformed metadata: {problems[0]}{more}')
    metadata = from_yaml(document)
    metadata.stated_message_count = document['rosbag2_bagfile_information']['message_count']
    return metadata


def from_yaml(document: Any) -> BagMetadata:
    """Build the model from an already validated document."""
    info = document['rosbag2_bagfile_information']
    topics = [TopicRecord(name=e['topic_metadata']['name'], type=e['topic_metadata']['type'],
                          type_description_hash=e['topic_metadata']['type_description_hash'],
                          offered_qos_profiles=list(e['topic_metadata']['offered_qos_profiles']),
                          serialization_format=e['topic_metadata']['serialization_format'],
                          message_count=e['message_count'])
              for e in info['topics_with_message_count']]
    files = [FileRecord(path=f['path'], starting_time=f['starting_time']['nanoseconds_since_epoch'],
                        duration=f['duration']['nanoseconds'], message_count=f['message_count'])
             for f in info['files']]
    # Bags whose files list is empty but relative_file_paths is not (older writers): keep the paths.
    listed = {f.path for f in files}
    files += [FileRecord(path=p) for p in info['relative_file_paths'] if p not in listed]
    return BagMetadata(topics=topics, files=files, storage_identifier=info['storage_identifier'],
                       compression_format=info['compression_format'],
                       compression_mode=info['compression_mode'],
                       custom_data=dict(info['custom_data'] or {}), ros_distro=info['ros_distro'],
                       version=info['version'])
