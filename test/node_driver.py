"""Driving a node's callbacks in process, without DDS between the test and the node.

The node is built normally (its publishers exist), but the test hands serialized messages straight to
its subscription callbacks and records what it publishes by wrapping the publishers' ``publish``. The
node clock is simulated time set by the test (``use_sim_time`` and the clock's ROS time override),
and timers are not spun: the test calls the timer callbacks itself. A message then costs a few tens
of microseconds, so fuzzing with ten thousands of them stays fast.

    from node_driver import drive, set_clock   # pytest puts test/ on sys.path
"""
import struct

from rclpy.time import Time

from rukf_ros.cdr import JointStateWriter
from rukf_ros.nodes.joint_state import decode_joint_state

ESTIMATE_WRITER = JointStateWriter(['motor_joint', 'motor_joint_std'], (2, 2, 2))
FRICTION_WRITER = JointStateWriter(['alpha0', 'alpha1', 'alpha2', 'alpha0_std', 'alpha1_std',
                                    'alpha2_std'], (6, 0, 0))
COMMAND_WRITER = JointStateWriter(['motor_joint'], (0, 0, 1))


def estimate_bytes(stamp: int, theta: float, omega: float) -> bytes:
    return ESTIMATE_WRITER.encode(stamp, theta, 1e-4, omega, 1e-2, 0.0, 0.0)


def friction_bytes(stamp: int, alpha=(0.3, 0.2, 0.02)) -> bytes:
    return FRICTION_WRITER.encode(stamp, *alpha, 0.01, 0.01, 0.001)


def command_bytes(stamp: int, torque: float) -> bytes:
    return COMMAND_WRITER.encode(stamp, torque)


class Published:
    """What one publisher sent, decoded: ``(stamp_ns, names, position, velocity, effort)`` tuples."""

    def __init__(self, publisher):
        self.messages: list[tuple] = []
        self._publish = publisher.publish
        publisher.publish = self._record

    def _record(self, msg) -> None:
        if isinstance(msg, (bytes, bytearray)):
            sec, nanosec, names, position, velocity, effort = decode_joint_state(bytes(msg))
            self.messages.append((sec * 1_000_000_000 + nanosec, names, position, velocity, effort))
        else:
            self.messages.append(msg)
        self._publish(msg)

    def __len__(self) -> int:
        return len(self.messages)

    def __getitem__(self, index):
        return self.messages[index]


def set_clock(node, ns: int) -> None:
    """Set a ``use_sim_time`` node's clock to ``ns`` (as a /clock message would)."""
    node.get_clock().set_ros_time_override(Time(nanoseconds=int(ns)))


class Warnings:
    """Counts a node's WARN/ERROR log lines (replaces ``node.get_logger``)."""

    def __init__(self, node):
        self.lines: list[str] = []
        self._logger = node.get_logger()
        node.get_logger = lambda: self

    def warning(self, text, **kwargs):
        self.lines.append(text)

    warn = warning
    error = warning

    def info(self, text, **kwargs):
        pass

    def debug(self, text, **kwargs):
        pass


def joint_state_bytes(sec: int, nanosec: int, names, position=(), velocity=(), effort=()) -> bytes:
    """A serialized JointState with any stamp fields (also out of range), names and array sizes."""
    writer = JointStateWriter(list(names), (len(position), len(velocity), len(effort)))
    data = bytearray(writer.encode(0, *position, *velocity, *effort))
    struct.pack_into('<iI', data, 4, sec, nanosec)
    return bytes(data)
