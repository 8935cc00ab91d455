"""fused_loop: motor_sim, rukf_estimator and controller in ONE process and ONE loop, each sample handed from one
node to the next by a direct call -- the fast layout, the way ros2_control runs a drive's hardware interface
and its controllers in the controller manager's loop.

    ros2 run rukf_ros fused_loop [--record] --ros-args --params-file motor_sim.yaml \\
        --params-file rukf_estimator.yaml --params-file controller.yaml -p motor_sim:real_time_factor:=1.0

The nodes are the same classes, with the same parameters, as the separate executables and
``closed_loop_container``; what differs is how a message between two of them travels. Every topic is still
published, unchanged, for observers (a recorder, ``ros2 topic echo``, the runner's monitor); a topic one member
publishes and another subscribes is in addition handed over in the process (:class:`InProcessLinks`): the
subscriber's own callback is called with the very bytes published, after the publishing callback returns, in
publication order. The subscription itself is removed, so nothing arrives twice and no DDS reader is on the
loop's path: encoder sample -> estimate -> torque command is one call chain, no DDS write to a reader of this
process, no take, no executor dispatch. On simulated time the nodes' clocks are set from motor_sim's ``/clock``
the same way (their ``/clock`` subscriptions removed). On wall time the members downstream of the drive keep the
loop's time: their clocks are set from the stamp of each encoder sample as it is published (ROS time override,
as a time source does), so that an estimate is judged against the newest sample, not the wall clock. The chain is
one sequence: when the whole loop is late (a stall of the process), every member is late alike and the estimate
of the newest sample is still the newest information there is; judged on the wall clock it was refused as stale
and the drive braked the motor through the catch-up (a 13 ms stall gave 0.79 rad of tracking error). The
executor still serves timers (watchdog, diagnostics) and the parameter services, once per delivered chain
(:class:`FusedExecutor`).

Inputs from outside the process on a fused topic are not taken: the loop is closed inside (a second
controller's ``/motor/torque_command`` does not reach this drive). ``--record`` adds the recorder as a node
of this process with its own thread, taking every topic through DDS like any observer.
"""
import sys
from collections import deque
from collections.abc import Callable, Sequence

from rclpy.clock import ClockType
from rclpy.time import Time

from rukf_ros.cdr import decode_clock
from rukf_ros.cdr.joint_state import header_stamp
from rukf_ros.nodes import topics
from rukf_ros.nodes.container import run_container
from rukf_ros.nodes.controller import ControllerNode
from rukf_ros.nodes.motor_sim import MotorSimNode
from rukf_ros.nodes.rukf_estimator import EstimatorNode

NODE_CLASSES = (MotorSimNode, EstimatorNode, ControllerNode)


class InProcessLinks:
    """The hand-over between the members of one process: for each topic that one of them publishes and another
    subscribes, the publisher's ``publish`` also queues the published bytes for that subscription's callback, and
    :meth:`deliver` runs the queue (first in, first out, what a delivery queues included)."""

    def __init__(self, nodes: Sequence) -> None:
        self.queue: deque[tuple[Callable, bytes]] = deque()
        self.delivered = 0
        published = {pub.topic_name for node in nodes for pub in node.publishers}
        self.fused_topics: dict[str, list[Callable]] = {}
        sim_clocks = []
        for node in nodes:
            for sub in list(node.subscriptions):
                if sub.topic_name == topics.CLOCK and topics.CLOCK in published:
                    # The time source's: the node's clock is set directly from the published stamps instead.
                    sim_clocks.append(node.get_clock())
                    node.destroy_subscription(sub)
                elif sub.topic_name in published and sub.topic_name != topics.CLOCK:
                    self.fused_topics.setdefault(sub.topic_name, []).append(sub.callback)
                    node.destroy_subscription(sub)
        # On wall time (nothing publishes /clock) the members downstream of the drive keep the loop's time.
        loop_clocks = []
        if topics.CLOCK not in published and topics.ENCODER in self.fused_topics:
            for node in nodes:
                if not any(pub.topic_name == topics.ENCODER for pub in node.publishers):
                    clock = node.get_clock()
                    # What a TimeSource does under use_sim_time; here the encoder stamps are the time source.
                    clock._set_ros_time_is_active(True)
                    loop_clocks.append(clock)
        self.loop_clocks = loop_clocks
        for node in nodes:
            for pub in node.publishers:
                if pub.topic_name in self.fused_topics:
                    publish = pub.publish
                    if pub.topic_name == topics.ENCODER and loop_clocks:
                        publish = self._time_tee(publish, loop_clocks, header_stamp)
                    pub.publish = self._tee(publish, self.fused_topics[pub.topic_name])
                elif pub.topic_name == topics.CLOCK and sim_clocks:
                    pub.publish = self._time_tee(pub.publish, sim_clocks, decode_clock)

    def _tee(self, publish, callbacks: list[Callable]):
        queue = self.queue

        def publish_and_hand_over(data: bytes) -> None:
            publish(data)                      # for the observers, unchanged
            for callback in callbacks:
                queue.append((callback, data))
        return publish_and_hand_over

    @staticmethod
    def _time_tee(publish, clocks, stamp_of):
        """``publish``, then ``clocks`` set to ``stamp_of(data)`` (ns; None: left as they are), as the time source's
        ``/clock`` callback does."""
        def publish_and_set(data: bytes) -> None:
            publish(data)
            stamp = stamp_of(data)
            if stamp is not None:
                now = Time(nanoseconds=stamp, clock_type=ClockType.ROS_TIME)
                for clock in clocks:
                    clock.set_ros_time_override(now)
        return publish_and_set

    def deliver(self) -> bool:
        """Hand over everything queued; whether there was anything."""
        queue = self.queue
        if not queue:
            return False
        while queue:
            callback, data = queue.popleft()
            callback(data)
            self.delivered += 1
        return True


class FusedExecutor:
    """The executor motor_sim's sample loop spins, with the hand-over first: ``spin_once`` delivers the queued
    chain (the sample's estimate and command), then serves what the executor has ready (timers, parameter
    services) without waiting; with nothing queued it is the executor's own ``spin_once``."""

    def __init__(self, executor, links: InProcessLinks) -> None:
        self.executor = executor
        self.links = links

    def spin_once(self, timeout_sec: float | None = None) -> None:
        if self.links.deliver():
            self.executor.spin_once(timeout_sec=0.0)
        else:
            self.executor.spin_once(timeout_sec=timeout_sec)

    def __getattr__(self, name):
        return getattr(self.executor, name)


def fuse(nodes: Sequence, executor) -> FusedExecutor:
    """``run_nodes``' wiring hook: link ``nodes`` in the process and return the executor their loop spins."""
    links = InProcessLinks(nodes)
    for node in nodes:
        pacer = getattr(node, 'pacer', None)
        if pacer is not None:     # the drive: one serve hands its sample's chain over, late or not
            pacer.serve_late = True
    if nodes:   # said once: why `ros2 topic info` shows no subscriber of this process on these topics
        nodes[0].get_logger().info(f'fused loop: {", ".join(sorted(links.fused_topics)) or "nothing"} handed over '
                                   'in the process (published for observers too; not taken from outside)')
    return FusedExecutor(executor, links)


def main(args: Sequence[str] | None = None) -> int:
    """fused_loop."""
    return run_container(list(NODE_CLASSES), args, wire=fuse)


if __name__ == '__main__':
    sys.exit(main())
