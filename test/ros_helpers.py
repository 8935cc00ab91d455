"""Shared fixtures for the ROS tests: an rclpy context per test, a probe node that publishes and
collects messages, spinning until a condition holds, and node subprocesses.

DDS isolation (a ROS domain of its own per pytest run, localhost discovery) is set in conftest.py
before rclpy is imported; subprocesses inherit it. Waits are on conditions with generous timeouts,
never on wall-clock speed.

    from ros_helpers import Probe, start_node   # pytest puts test/ on sys.path

The ``ros_context`` fixture lives in conftest.py.
"""
import contextlib
import math
import time
from collections.abc import Callable
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from rukf_ros.estimation.blas_threads import limit_blas_threads
from rukf_ros.nodes.joint_state import joint_state
from rukf_ros.nodes.qos import DATA_QOS
from rukf_ros.runner.processes import NodeProcess, child_environment, node_command

limit_blas_threads(1)

#: Generous: the 2-core CI machine is shared with other jobs.
TIMEOUT = 30.0
REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / 'config'


@contextlib.contextmanager
def context_scope():
    """A fresh rclpy context, always shut down."""
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def overrides(**values) -> list[Parameter]:
    """``parameter_overrides`` for a node constructor."""
    return [Parameter(name, value=value) for name, value in values.items()]


class Probe:
    """A test-side node plus an executor that also spins the nodes under test.

    ``probe.publisher(topic, type)``, ``probe.collect(topic, type)`` (returns the list messages are
    appended to), ``probe.spin_until(predicate)``, ``probe.spin_for(seconds)``.
    """

    def __init__(self, context, *nodes: Node, name: str = 'test_probe'):
        self.context = context
        self.node = Node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.nodes = list(nodes)
        for node in nodes:
            self.executor.add_node(node)
        self._publishers: dict[str, object] = {}

    def add(self, node: Node) -> Node:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def publisher(self, topic: str, msg_type, qos=DATA_QOS):
        if topic not in self._publishers:
            self._publishers[topic] = self.node.create_publisher(msg_type, topic, qos)
        return self._publishers[topic]

    def collect(self, topic: str, msg_type, qos=DATA_QOS, callback: Callable | None = None):
        received: list = []

        def on_message(msg):
            received.append(msg)
            if callback is not None:
                callback(msg)

        self.node.create_subscription(msg_type, topic, on_message, qos)
        return received

    def wait_for_match(self, topic: str, subscribers: int = 1, timeout: float = TIMEOUT) -> None:
        """Spin until ``topic``'s publisher from this probe has matched ``subscribers`` readers."""
        publisher = self._publishers[topic]
        assert self.spin_until(lambda: publisher.get_subscription_count() >= subscribers, timeout), \
            f'{topic}: no subscriber matched'

    def wait_for_publisher(self, topic: str, timeout: float = TIMEOUT) -> None:
        assert self.spin_until(lambda: self.node.count_publishers(topic) >= 1, timeout), \
            f'{topic}: no publisher in the graph'

    def spin_until(self, predicate: Callable[[], bool], timeout: float = TIMEOUT) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            node.destroy_node()
        self.node.destroy_node()


def declared_default(specs, name: str):
    """The default a node declares for its parameter ``name`` (``specs``: the node module's PARAMETERS)."""
    return next(spec.default for spec in specs if spec.name == name)


def stamp_of(seconds: float) -> int:
    """Stamp in integer nanoseconds for ``seconds``."""
    return int(round(seconds * 1e9))


def encoder_msg(t: float, angle: float, joint: str = 'motor_joint'):
    return joint_state(stamp_of(t), [joint], position=[angle])


def torque_msg(t: float, torque: float, joint: str = 'motor_joint'):
    return joint_state(stamp_of(t), [joint], effort=[torque])


def finite_message(msg) -> bool:
    return all(math.isfinite(v) for v in (*msg.position, *msg.velocity, *msg.effort))


def diagnostic_values(array, node_name: str) -> dict[str, str] | None:
    """KeyValues of ``node_name``'s status in a DiagnosticArray, or None."""
    for status in array.status:
        if status.name.endswith(node_name):
            return {kv.key: kv.value for kv in status.values}
    return None


def start_node(module: str, log_dir: Path, params: dict | None = None,
               params_file: bool = True, ros_args=()) -> NodeProcess:
    """Start ``rukf_ros.nodes.<module>`` as a subprocess with its config file and ``params``."""
    files = [CONFIG / f'{module}.yaml'] if params_file and (CONFIG / f'{module}.yaml').exists() else []
    return NodeProcess(module, node_command(module, params or {}, params_files=files,
                                            ros_args=ros_args), log_dir, child_environment())
