"""``/diagnostics`` publishing: one DiagnosticStatus per node, on a steady (wall) clock timer.

The timer runs on the steady clock, not ROS time, so a node keeps reporting (e.g. "time since last
input") while simulated time stands still. The header stamp is the graph's time: the node clock
(simulated time under ``use_sim_time``), or what the node passes as ``stamp`` -- motor_sim, the
clock source, stamps with the simulated time it publishes on ``/clock``.
"""
from collections.abc import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from rukf_ros.nodes import topics
from rukf_ros.nodes.parameters import ParameterSpec
from rukf_ros.nodes.qos import DIAGNOSTICS_QOS

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE

#: ``(level, message, values)``; values are formatted with ``str`` (floats with 6 significant digits).
StatusReport = tuple[bytes, str, Mapping[str, object]]

#: The period parameter of every node that publishes diagnostics.
PERIOD_PARAMETER = ParameterSpec('diagnostics_period', 1.0, '/diagnostics period; at least 0.01 '
                                 '(faster reports take the CPU a 1 kHz loop needs)', unit='wall s',
                                 minimum=0.01, maximum=60.0, runtime=True)


def _text(value: object) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    return str(value)


class DiagnosticsPublisher:
    """Publishes ``report()`` every ``period`` seconds of wall time on ``/diagnostics``.

    ``stamp()``: the header stamp in ns (default: the node clock's now).
    """

    def __init__(self, node: Node, report: Callable[[], StatusReport], period: float,
                 on_publish: Callable[[], None] = lambda: None,
                 stamp: Callable[[], int] | None = None):
        self._node = node
        self._stamp = stamp or (lambda: node.get_clock().now().nanoseconds)
        self._report = report
        self._on_publish = on_publish
        self._publisher = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, DIAGNOSTICS_QOS)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = node.create_timer(period, self.publish, clock=self._steady)

    def set_period(self, period: float) -> None:
        self._timer.timer_period_ns = int(period * 1e9)
        self._timer.reset()

    def build(self) -> DiagnosticArray:
        level, message, values = self._report()
        # Fully qualified: two estimators in two namespaces are two statuses.
        status = DiagnosticStatus(level=level, name=f'rukf_ros: {self._node.get_fully_qualified_name()}',
                                  message=message, hardware_id=self._node.get_fully_qualified_name())
        status.values = [KeyValue(key=str(k), value=_text(v)) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        sec, nanosec = divmod(int(self._stamp()), 1_000_000_000)
        array.header.stamp.sec, array.header.stamp.nanosec = sec, nanosec
        return array

    def publish(self) -> None:
        self._publisher.publish(self.build())
        self._on_publish()
