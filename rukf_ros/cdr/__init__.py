"""Hand-written CDR for the messages of the closed loop: pure Python + numpy, no rclpy, no rosbags.

rclpy converts every typed message between Python objects and C structs on publish and take (~20-30 us
each way per JointState); the nodes publish ``bytes`` and subscribe with ``raw=True`` instead, and the bag
tools read ~10^6 messages per 400 s run, where the generic ``rosbags`` deserialiser costs tens of
microseconds each. Both use this package:

* :mod:`~rukf_ros.cdr.wire`         the encapsulation header, alignment, :class:`CdrError` (the one error)
* :mod:`~rukf_ros.cdr.joint_state`  ``sensor_msgs/JointState``: precompiled :class:`JointStateWriter` for the
  1 kHz publishers, generic :func:`~rukf_ros.cdr.joint_state.encode` / ``decode`` and a numpy ``decode_batch``
* :mod:`~rukf_ros.cdr.clock`        ``rosgraph_msgs/Clock``

It sits below both the bag storage layer and the nodes. Checked against rclpy's serialiser and the rosbags
typestore in test/test_cdr.py.
"""
from .clock import decode as decode_clock
from .clock import encode as encode_clock
from .joint_state import JointStateWriter
from .wire import CdrError

__all__ = ['CdrError', 'JointStateWriter', 'decode_clock', 'encode_clock']
