"""recorder: record topics of the running graph into a rosbag2 MCAP bag (metadata.yaml version 9).

    recorder --ros-args -p output:=<bag dir> -p topics:="[/motor/encoder, /clock]"   # [] = default set

Topics are subscribed as serialized CDR (``raw=True``, nothing is deserialised) once a publisher shows
up in the graph (checked every ``discovery_period``). The subscription's QoS follows what the
publishers offer, as rosbag2 does: RELIABLE only if every publisher is reliable (else BEST_EFFORT),
TRANSIENT_LOCAL only if every publisher is; KEEP_LAST ``queue_depth``. The bag stores each
publisher's offered profile and the RIHS01 type hash the publisher advertised.

Messages are taken in batches (every ``batch_period``) straight from the subscriptions and written in
DDS receive order, with ``log_time`` = receive time (with ``use_sim_time``: the newest ``/clock``
received before the message; else the DDS receive time) and ``publish_time`` = the sender's
timestamp.

Durability (:class:`rukf_ros.bag.writer.BagWriter`): chunks are written out every ``flush_interval`` s
and fsync'ed in the background, so SIGKILL loses at most that much; SIGINT/SIGTERM drain what is
queued, close the bag (summary, metadata.yaml) and print ``RUKF_STATS`` with the per-topic
``received`` counts.
"""
import importlib
import time
from datetime import datetime

from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from rukf_ros.bag import metadata as md
from rukf_ros.bag.types import is_known
from rukf_ros.bag.writer import COMPRESSIONS, BagWriter
from rukf_ros.cdr import CdrError, decode_clock
from rukf_ros.nodes import topics as graph_topics
from rukf_ros.nodes.base import RukfNode
from rukf_ros.nodes.direct_take import take_waiting
from rukf_ros.nodes.parameters import ParameterError, ParameterSpec
from rukf_ros.nodes.runtime import EXIT_FAILURE, SPIN_PERIOD, run_node

NODE_NAME = 'recorder'

PARAMETERS = (
    ParameterSpec('output', '', 'bag directory to create; empty: rukf_bag_<date>_<time> here'),
    ParameterSpec('topics', [], 'topics to record; empty: everything the closed loop publishes '
                  f'({", ".join(graph_topics.RECORDED)})'),
    ParameterSpec('compression', 'zstd', 'MCAP chunk compression', choices=tuple(sorted(COMPRESSIONS))),
    ParameterSpec('chunk_size', 262144, 'message data per MCAP chunk', unit='bytes', minimum=1024,
                  maximum=1 << 30),
    ParameterSpec('flush_interval', 0.5, 'time between chunk flushes (then fsync): the most a '
                  'SIGKILL can lose', unit='s', minimum=0.01, maximum=3600.0),
    ParameterSpec('max_bag_size', 0, 'split into a new .mcap file past this size; 0 = never', unit='bytes',
                  minimum=0, maximum=1 << 50),
    ParameterSpec('max_bag_duration', 0.0, 'split when a file spans this long; 0 = never', unit='s',
                  minimum=0.0, maximum=1e7),
    ParameterSpec('queue_depth', 10000, 'KEEP_LAST depth of each subscription (as deep as the writers\' '
                  'history: what a recorder stalled behind a fast lock-step loop catches up on)', minimum=1,
                  maximum=100000),
    ParameterSpec('discovery_period', 0.1, 'time between looks for publishers of missing topics', unit='s',
                  minimum=0.01, maximum=60.0),
    ParameterSpec('batch_period', 0.005, 'time to let messages queue up between takes (at most '
                  'queue_depth per topic may arrive meanwhile)', unit='s', minimum=0.0, maximum=1.0),
    ParameterSpec('drain_time', 0.3, 'on shutdown, how long to keep taking queued messages', unit='s',
                  minimum=0.0, maximum=60.0),
)


def _duration(value) -> dict:
    sec, nsec = divmod(int(value.nanoseconds), 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def offered_profile(qos: QoSProfile) -> dict:
    """An rclpy QoS profile (as reported for a publisher) as a rosbag2 version-9 map."""
    return md.qos_profile(reliability=qos.reliability.name.lower(), durability=qos.durability.name.lower(),
                          history=qos.history.name.lower(), depth=qos.depth,
                          liveliness=qos.liveliness.name.lower(), deadline=_duration(qos.deadline),
                          lifespan=_duration(qos.lifespan),
                          liveliness_lease_duration=_duration(qos.liveliness_lease_duration),
                          avoid_ros_namespace_conventions=qos.avoid_ros_namespace_conventions)


def request_for(offers: list[QoSProfile], depth: int) -> QoSProfile:
    """The subscription QoS that matches every offer (rosbag2's adapt_request_to_offers)."""
    reliable = bool(offers) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
    latched = bool(offers) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def message_class(msgtype: str):
    """``'pkg/msg/Name'`` -> the Python message class."""
    package, kind, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), name)


class Recorder(RukfNode):
    NODE_NAME = NODE_NAME
    RELATIVE_TOPICS = False     # records each topic under the name it is given
    # rclpy 7.1's EventsExecutor fails on raw subscriptions ("null argument to internal routine"),
    # so the recorder stays on the SingleThreadedExecutor.
    EVENTS_EXECUTOR = False
    PARAMETERS = PARAMETERS
    # Subscribes (raw) to each topic of `topics` once it has a publisher; publishes nothing.

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        p = self.params
        wanted = [t for t in p['topics'] if t] or list(graph_topics.RECORDED)
        bad = [t for t in wanted if not t.startswith('/')]
        if bad:
            raise ParameterError(f"invalid parameter 'topics': {bad[0]!r} is not an absolute topic name")
        self.wanted: list[str] = list(dict.fromkeys(wanted))
        output = p['output'] or datetime.now().strftime('rukf_bag_%Y%m%d_%H%M%S')
        try:
            self.writer = BagWriter(output, compression=p['compression'], chunk_size=p['chunk_size'],
                                    flush_interval=p['flush_interval'], max_file_size=p['max_bag_size'],
                                    max_file_duration=p['max_bag_duration'],
                                    custom_data={'recorded_by': 'rukf_ros recorder'})
        except (ValueError, OSError) as exc:
            raise ParameterError(f"invalid parameter 'output': {exc}") from None
        self.output = str(self.writer.path)
        self._recorded_subs: dict[str, object] = {}
        self._topic_ids: dict[str, int] = {}
        self._active = []   # (topic, topic id, subscription)
        self._node_clock = self.get_clock()
        self._sim_time = bool(self.get_parameter('use_sim_time').value)
        self._sim_now = 0   # newest recorded /clock (ns)
        # On simulated time, messages received before the first time is known (no /clock yet): written with
        # that first time once it comes, never with 0 (a bag "0.000 .. 208.810 s").
        self._before_time: list[tuple] = []
        self._discover()
        # Wall-clock timers: on simulated time the node clock stands still until /clock is recorded.
        self._discovery_timer = self.create_timer(p['discovery_period'], self._discover,
                                                  clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._flush_timer = self.create_timer(p['flush_interval'], self.writer.flush_if_due,
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))

    def startup_summary(self) -> str:
        return (f'recording {len(self.wanted)} topics ({", ".join(self.wanted)}) into {self.output}, '
                f'{self.params["compression"]} chunks; clock: {self.clock_summary()} receive times')

    def _discover(self):
        for topic in self.wanted:
            if topic in self._recorded_subs:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            msgtype = publishers[0].topic_type
            others = {p.topic_type for p in publishers} - {msgtype}
            if others:
                self.get_logger().warn(f'{topic}: publishers disagree on the type ({msgtype}, '
                                       f'{", ".join(sorted(others))}); recording {msgtype}')
            if not is_known(msgtype):
                self.get_logger().error(f'{topic}: type {msgtype} is not a Jazzy type; not recorded')
                self._recorded_subs[topic] = None
                continue
            same_type = [p for p in publishers if p.topic_type == msgtype]
            advertised = same_type[0].topic_type_hash
            digest = f'RIHS01_{advertised.value.hex()}' if advertised.version == 1 else None
            offers = [p.qos_profile for p in same_type]
            topic_id = self.writer.add_topic(topic, msgtype, [offered_profile(q) for q in offers],
                                             type_hash=digest)
            self._topic_ids[topic] = topic_id
            # No QoS event handlers: each would add an entity to every wait of the executor.
            subscription = self.create_subscription(
                message_class(msgtype), topic, self._callback(topic, topic_id),
                request_for(offers, self.params['queue_depth']), raw=True,
                event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
            self._recorded_subs[topic] = subscription
            self._active.append((topic, topic_id, subscription))
            self.get_logger().info(f'recording {topic} ({msgtype}, '
                                   f'{request_for(offers, 1).reliability.name.lower()})')

    def _callback(self, topic: str, topic_id: int):
        """The executor's path (one message per wake-up); :meth:`_drain` takes the rest."""
        def on_message(data: bytes, info: dict):
            self._write_batch([(info.get('received_timestamp') or 0, topic_id, topic, data,
                                info.get('source_timestamp'))])
        return on_message

    def _drain(self):
        """Take every queued message of every recorded topic directly from its subscription.

        rclpy's executor costs ~100 us per callback, more than the rest of recording a message; one
        wake-up of the executor followed by direct takes keeps up with ~7 kHz of closed-loop traffic.
        Messages of one drain are written in the order DDS received them (``received_timestamp``).
        """
        batch = []
        for topic, topic_id, sub in self._active:
            for data, info in take_waiting(self, sub):
                batch.append((info.get('received_timestamp') or 0, topic_id, topic, data,
                              info.get('source_timestamp')))
        if batch:
            batch.sort(key=lambda item: item[0])
            self._write_batch(batch)

    def _write_batch(self, batch):
        """Write messages in receive order. Receive time on simulated time is the newest /clock
        received before the message (when /clock is recorded: the node clock is only updated between
        batches, so it lags), else the node clock; on wall time it is the DDS receive time."""
        received = self.counters.received
        clock_id = self._topic_ids.get('/clock')
        if self._sim_time and clock_id is None:
            now = self._node_clock.now().nanoseconds
        for received_ns, topic_id, topic, data, source_ns in batch:
            if self._sim_time:
                if topic_id == clock_id:
                    try:
                        self._sim_now = max(self._sim_now, decode_clock(data))
                    except CdrError:        # not a Clock: the time stays the last good one
                        pass
                log_time = self._sim_now if clock_id is not None else now
                if log_time <= 0:           # no simulated time yet: held until there is one
                    self._before_time.append((topic_id, topic, data, source_ns))
                    continue
                if self._before_time:
                    self._write_held(log_time)
            else:
                log_time = received_ns or time.time_ns()
            received[topic] += 1
            self._write(topic_id, topic, log_time, data, source_ns)

    def _write(self, topic_id, topic, log_time, data, source_ns) -> None:
        try:
            self.writer.write(topic_id, log_time, data, source_ns)
        except ValueError:   # a time the bag cannot hold: counted, the recording goes on
            self.counters.drop(topic, 'bad_time')

    def _write_held(self, log_time: int | None = None) -> None:
        """Write the messages held for want of a simulated time at ``log_time`` (the first one known); at the
        end of a recording that never had one, at the wall time of the close, with a warning."""
        if log_time is None:
            log_time = time.time_ns()
            self.get_logger().warning(f'{len(self._before_time)} messages recorded without any simulated time '
                                      '(no /clock): written at the wall time of the close')
        held, self._before_time = self._before_time, []
        for topic_id, topic, data, source_ns in held:
            self.counters.received[topic] += 1
            self._write(topic_id, topic, log_time, data, source_ns)

    def run(self, executor, stop):
        try:
            batch_period = self.params['batch_period']
            while not stop.is_set() and not self.done and self.context.ok():
                executor.spin_once(timeout_sec=SPIN_PERIOD)
                self._drain()
                # Let messages pile up in the subscriptions' queues (queue_depth each) and take them
                # in one go: the executor's wake-up, not the message, is the expensive part.
                time.sleep(batch_period)
            # Take what is still queued, then close: a clean stop loses nothing that arrived.
            deadline = time.monotonic() + self.params['drain_time']
            while time.monotonic() < deadline and self.context.ok():
                executor.spin_once(timeout_sec=0.02)
                self._drain()
        except Exception as exc:  # keep the bag valid whatever happened
            self.get_logger().error(f'recording failed: {exc}')
            self.exit_code = EXIT_FAILURE
        finally:
            try:
                if self._before_time:
                    self._write_held()
            except Exception as exc:  # (a full disk: the close below still ends the file as it is)
                self.get_logger().error(f'recording failed: {exc}')
                self.exit_code = EXIT_FAILURE
            try:
                self.writer.close()    # after a write error: the file as it is, for `rukf-bag recover`
            except OSError as exc:
                self.get_logger().error(f'closing the bag failed: {exc}')
                self.exit_code = EXIT_FAILURE

    def stats(self) -> dict:
        stats = super().stats()
        stats['bag'] = self.output
        stats['recorded'] = self.writer.message_counts()
        stats['missing_topics'] = [t for t in self.wanted if t not in self._topic_ids]
        if self.writer.failure:   # through the stats line: a full disk may not take the log
            stats['error'] = f'recording failed: {self.writer.failure}'
        return stats


def main(args=None) -> int:
    return run_node(Recorder, args)


if __name__ == '__main__':
    import sys
    sys.exit(main())
