"""Message types as rosbag2 Jazzy stores them: definitions, RIHS01 type hashes, generic (de)serialisation.

Everything comes from the ``rosbags`` Jazzy typestore, whose RIHS01 hashes equal the ones rclpy reports
for live Jazzy endpoints (checked in test/test_bag_format.py), so a bag written offline carries the same
``type_description_hash`` as one recorded from a running graph.
"""
from functools import cache, lru_cache
from typing import Any

from rosbags.typesys import Stores, get_typestore

from .errors import BagError

JOINT_STATE = 'sensor_msgs/msg/JointState'
CLOCK = 'rosgraph_msgs/msg/Clock'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'


@lru_cache(maxsize=1)
def typestore():
    """The Jazzy typestore (built once; it is immutable for our purposes)."""
    return get_typestore(Stores.ROS2_JAZZY)


def is_known(msgtype: str) -> bool:
    return msgtype in typestore().types


@cache
def message_definition(msgtype: str) -> str:
    """The concatenated ``.msg`` definition rosbag2 puts into an MCAP schema record (encoding ros2msg)."""
    if not is_known(msgtype):
        raise ValueError(f'message type {msgtype!r} is not in the Jazzy typestore')
    text, _ = typestore().generate_msgdef(msgtype, ros_version=2)
    return text


@cache
def type_hash(msgtype: str) -> str:
    """RIHS01 type description hash, ``'RIHS01_<64 hex>'``."""
    if not is_known(msgtype):
        raise ValueError(f'message type {msgtype!r} is not in the Jazzy typestore')
    return typestore().hash_rihs01(msgtype)


def deserialize(data: bytes, msgtype: str, *, path: Any = '<bag>') -> Any:
    """CDR bytes -> rosbags message object; a decoding failure is a :class:`BagError` naming ``path``."""
    try:
        return typestore().deserialize_cdr(data, msgtype)
    except Exception as exc:  # rosbags raises several types for broken data
        raise BagError(path, f'cannot decode a {msgtype} message: {exc}') from None


def serialize(message: Any, msgtype: str) -> bytes:
    return bytes(typestore().serialize_cdr(message, msgtype))
