"""The runner's in-process monitor node: true state and reference, for the tracking error.

It subscribes to only these two topics (serialized, ``raw=True``), to keep the runner's share of the CPU
small; the estimates' figures come from the estimator's stats line. Its subscriptions report how many
publishers they are matched to, so the runner starts motor_sim only once the controller's reference
reaches the monitor (no first samples lost to discovery). It spins in a thread of its own.
"""
import math
import threading
import time

from rukf_ros.cdr import CdrError
from rukf_ros.cdr.joint_state import decode
from rukf_ros.nodes import topics

#: The monitor's node name; the summary lists it as a subscriber.
MONITOR = 'closed_loop_monitor'


class Monitor:
    """In-process subscriber for the tracking error: true state and reference, matched by stamp.

    Only these two topics, to keep the runner's share of the CPU small; the estimates' figures come
    from the estimator's stats line.
    """

    def __init__(self):
        import rclpy
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState

        from rukf_ros.nodes.qos import DATA_QOS
        from rukf_ros.nodes.runtime import make_executor

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(MONITOR, context=self.context)
        self.received = {topics.TRUE_STATE: 0, topics.REFERENCE: 0}
        self.truth: dict[int, float] = {}
        self.reference: dict[int, float] = {}
        self.first_stamp: int | None = None   # the run's progress counts from it (wall stamps start at ~1.8e9 s)
        self.latest_stamp = 0

        def store(topic, table):
            def callback(data):
                self.received[topic] += 1
                try:
                    message = decode(data)
                except CdrError:
                    return
                stamp = message.stamp_ns
                table[stamp] = message.position[0] if message.position else math.nan
                if self.first_stamp is None:
                    self.first_stamp = stamp
                self.latest_stamp = max(self.latest_stamp, stamp)
            return callback

        # Publishers matched to our readers, per topic: the runner starts motor_sim only once the
        # controller's reference publisher is matched, so the first samples are not lost to us.
        self.matched = {topics.TRUE_STATE: 0, topics.REFERENCE: 0}

        def on_matched(topic):
            def callback(info):
                self.matched[topic] = info.current_count
            return callback

        for topic, table in ((topics.TRUE_STATE, self.truth), (topics.REFERENCE, self.reference)):
            self.node.create_subscription(
                JointState, topic, store(topic, table), DATA_QOS, raw=True,
                event_callbacks=SubscriptionEventCallbacks(matched=on_matched(topic)))
        self.executor = make_executor(self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name='monitor', daemon=True)
        self._thread.start()

    def elapsed(self) -> float:
        """Seconds of the run's time the monitor has seen: the newest stamp less the first (simulated time
        and wall stamps alike)."""
        return 0.0 if self.first_stamp is None else (self.latest_stamp - self.first_stamp) * 1e-9

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self, settle: float = 0.3, limit: float = 5.0):
        """Take what has reached the monitor before closing: spin until nothing new arrived for ``settle`` s
        (at most ``limit`` s). The publishers wait for their messages to be acknowledged before they exit, so a
        monitor behind when the run ends (a loaded machine) still counts every message."""
        deadline = time.monotonic() + limit
        last, quiet_since = sum(self.received.values()), time.monotonic()
        while time.monotonic() < deadline and self._thread.is_alive():
            time.sleep(0.05)
            count = sum(self.received.values())
            if count != last:
                last, quiet_since = count, time.monotonic()
            elif time.monotonic() - quiet_since >= settle:
                break
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)

    def summary(self) -> dict:
        common = sorted(set(self.truth) & set(self.reference))
        errors = [self.truth[s] - self.reference[s] for s in common]
        rms = math.sqrt(sum(e * e for e in errors) / len(errors)) if errors else math.nan
        return {'tracking_rms': rms,
                'tracking_max': max((abs(e) for e in errors), default=math.nan),
                'tracking_samples': len(errors), 'received': dict(self.received),
                'missing_stamps': {topics.TRUE_STATE: _missing(self.truth, self.reference),
                                   topics.REFERENCE: _missing(self.reference, self.truth)}}


def _missing(table: dict[int, float], other: dict[int, float], show: int = 5) -> dict:
    """Stamps (s) the other topic has and this one lacks: how many, first and last few."""
    gone = sorted(set(other) - set(table))
    return {'count': len(gone), 'first': [g * 1e-9 for g in gone[:show]],
            'last': [g * 1e-9 for g in gone[-show:]]}
