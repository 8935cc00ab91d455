"""``rukf-bag play``: publish a bag's topics on their recorded timing, with ``/clock`` for sim-time nodes.

Messages go out in the bag's file order (the recorder's receive order), serialized as recorded, each
at wall time ``start + (log_time - first log_time) / rate``. ``/clock`` carries the bag's log time
(the recording's simulated time when it was recorded on sim time); the recorded ``/clock`` topic is
not replayed (it would fight the player's own). Each topic is published with the reliability and
durability its recording publisher offered, KEEP_LAST 100.

``--lock-step`` feeds a live estimator deterministically: no pacing; samples and torque commands go
out in the closed loop's order (sample k, command k, sample k+1, ...; the recorder's receive order may
differ); after each sample the player waits for the estimate stamped with it, and before the next
sample it gives the command (sent after the answer, as in the loop) ``lock_step_settle`` seconds to be
taken by the idle estimator. Which sample the estimator pairs a command with, and which samples it answers
(a duplicate or reordered stamp none, a held suspect stamp only with the sample after it) is decided by the
estimator's own stamp rules (:class:`~rukf_ros.motor_estimator.stamp_rules.StampRules`, run here on the
same stamps). A sample unanswered within ``lock_step_timeout`` is counted; ten in a row end the run.
The estimator's own output topics are then not replayed; the live estimates are compared with the
ones recorded in the bag (and can be recorded with ``--record-estimates``).
"""
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rukf_ros.bag.errors import BagError
from rukf_ros.bag.reader import BagReader, series_from_messages
from rukf_ros.bag.types import JOINT_STATE
from rukf_ros.control.supervisor import TIME_JUMP_THRESHOLD
from rukf_ros.motor_estimator.stamp_rules import MAX_GAP, USE, StampRules

from .comparison import compare, difference_table, recorded_quantities
from .replay_writer import ESTIMATOR_OUTPUTS

DEFAULT_DEPTH = 100


@dataclass(frozen=True)
class PlaySettings:
    rate: float = 1.0
    loop: bool = False
    passes: int = 0          # with loop: stop after this many passes (0 = until interrupted)
    topics: Sequence[str] | None = None       # None: every topic but /clock
    remap: dict[str, str] = field(default_factory=dict)
    publish_clock: bool = True
    clock_topic: str = '/clock'
    start_delay: float = 1.0
    lock_step: bool = False
    encoder_topic: str = '/motor/encoder'
    torque_topic: str = '/motor/torque_command'
    estimate_topic: str = '/rukf/state_estimate'
    parameters_topic: str = '/rukf/friction_parameters'
    lock_step_timeout: float = 2.0
    lock_step_settle: float = 0.002
    joint: str = 'motor_joint'
    # The live estimator's stamp rules (its parameters time_jump_threshold, max_gap, dt).
    time_jump_threshold: float = TIME_JUMP_THRESHOLD
    max_gap: float = MAX_GAP
    dt: float = 1e-3

    def __post_init__(self):
        if not self.rate > 0:
            raise ValueError(f'rate must be > 0, got {self.rate!r}')
        if self.lock_step and self.loop:
            raise ValueError('--lock-step and --loop do not go together')
        for name in ('start_delay', 'lock_step_timeout', 'lock_step_settle'):
            if getattr(self, name) < 0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)!r}')


@dataclass
class PlayResult:
    published: Counter = field(default_factory=Counter)
    clock_published: int = 0
    loops: int = 0
    lock_step_timeouts: int = 0
    live: dict[str, list[tuple]] = field(default_factory=dict)   # topic -> [(log_time_ns, bytes)]
    wall_time: float = 0.0


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    remap = {}
    for item in items:
        if ':=' not in item:
            raise ValueError(f'remap {item!r} is not FROM:=TO')
        source, target = item.split(':=', 1)
        if not source.startswith('/') or not target.startswith('/'):
            raise ValueError(f'remap {item!r}: both names must be absolute topic names')
        remap[source] = target
    return remap


def select_topics(reader: BagReader, settings: PlaySettings) -> list[str]:
    """The bag topics to publish; a :class:`BagError` names a requested topic the bag lacks."""
    names = [t.name for t in reader.topics]
    if settings.topics:
        missing = [t for t in settings.topics if t not in names]
        if missing:
            raise BagError(reader.path, f'no topic {missing[0]} (topics: {", ".join(names)})')
        chosen = list(settings.topics)
    else:
        own_clock = {settings.clock_topic, '/clock'} if settings.publish_clock else set()
        chosen = [n for n in names if n not in own_clock]
    if settings.lock_step:
        reader.require(settings.encoder_topic, JOINT_STATE)
        if reader.metadata.topic(settings.torque_topic) is not None:
            reader.require(settings.torque_topic, JOINT_STATE)
        if settings.encoder_topic not in chosen:
            raise BagError(reader.path, f'lock-step needs {settings.encoder_topic} among the played topics')
        outputs = set(ESTIMATOR_OUTPUTS) | {settings.estimate_topic, settings.parameters_topic}
        chosen = [n for n in chosen if n not in outputs]
    if not chosen:
        raise BagError(reader.path, 'no topic left to play')
    return chosen


def _stamp_of(data, reader, topic) -> int:
    from rukf_ros.cdr import joint_state as jsc
    try:
        return jsc.decode(data).stamp_ns
    except ValueError as exc:
        raise BagError(reader.path, f'a {topic} message does not decode as JointState: {exc}') from None


def lock_step_order(messages, settings: PlaySettings, commanded: set, sampled: set):
    """Reorder ``(topic, log_time, data)`` into the closed loop's causal order: sample k, then the
    command stamped k, then sample k+1. ``commanded``/``sampled`` are the command and sample stamps in
    the bag. The recorder's receive order need not be this one (it may get a command after the next
    sample, or, after a stall, a run of commands ahead of their samples), and the estimator must see
    each command before the next sample and keeps only the last 256 commands. The sample a command is
    paired with is the last one the estimator's stamp rules take (not a dropped or held one)."""
    from collections import deque

    from rukf_ros.cdr import joint_state as jsc
    rules = stamp_rules(settings)
    last_sample = None       # stamp of the last sample let out that the estimator takes
    sent_commands = set()
    held_samples = deque()
    held_commands = {}

    def sample_ready():
        return last_sample is None or last_sample not in commanded or last_sample in sent_commands

    def release():
        nonlocal last_sample
        while True:
            if held_samples and sample_ready():
                item = held_samples.popleft()
                used = [action[1] for action in rules.offer(item[3]) if action[0] is USE]
                if used:
                    last_sample = used[-1]
                yield item[:3]
                continue
            if last_sample in held_commands:
                item = held_commands.pop(last_sample)
                sent_commands.add(item[3])
                yield item[:3]
                continue
            return

    for topic, log_time, data in messages:
        if topic == settings.encoder_topic:
            held_samples.append((topic, log_time, bytes(data), jsc.decode(data).stamp_ns))
            yield from release()
        elif topic == settings.torque_topic:
            stamp = jsc.decode(data).stamp_ns
            if stamp in sampled and (last_sample is None or stamp > last_sample):
                held_commands[stamp] = (topic, log_time, bytes(data), stamp)   # its sample is not out yet
            else:
                sent_commands.add(stamp)
                yield topic, log_time, data
            yield from release()
        else:
            yield topic, log_time, data
    yield from release()
    for item in held_samples:
        yield item[:3]
    for stamp in sorted(held_commands):
        yield held_commands[stamp][:3]


def stamp_rules(settings: PlaySettings) -> StampRules:
    """The live estimator's stamp rules, for deciding what it pairs and answers."""
    return StampRules(settings.time_jump_threshold, settings.max_gap, settings.dt)


def _qos(record, depth=DEFAULT_DEPTH):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    offered = record.offered_qos_profiles[0] if record.offered_qos_profiles else {}
    reliability = (ReliabilityPolicy.BEST_EFFORT if offered.get('reliability') == 'best_effort'
                   else ReliabilityPolicy.RELIABLE)
    durability = (DurabilityPolicy.TRANSIENT_LOCAL if offered.get('durability') == 'transient_local'
                  else DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


@dataclass(frozen=True)
class _BagScan:
    """What one read of the bag found: its message count and, in lock-step, the command and sample stamps."""
    total: int
    commanded: set
    sampled: set


def _scan(reader: BagReader, chosen: Sequence[str], settings: PlaySettings) -> _BagScan:
    """Read the bag once up front: a truncated or corrupted file fails here, before anything is sent."""
    total = 0
    commanded, sampled = set(), set()
    for topic, _, data in reader.messages(chosen):
        total += 1
        if settings.lock_step and topic == settings.torque_topic:
            commanded.add(_stamp_of(data, reader, topic))
        elif settings.lock_step and topic == settings.encoder_topic:
            sampled.add(_stamp_of(data, reader, topic))
    return _BagScan(total, commanded, sampled)


def play(bag, settings: PlaySettings = PlaySettings(), *, progress=None, ros_args: Sequence[str] = ()) -> PlayResult:
    """Publish ``bag`` (module docstring). ``progress(done, total)`` per message. Validates the bag and
    the settings before any ROS entity exists."""
    reader = BagReader(bag)
    chosen = select_topics(reader, settings)
    scan = _scan(reader, chosen, settings)

    import rclpy
    context = rclpy.Context()
    rclpy.init(args=['rukf-bag', *ros_args], context=context)
    node = None
    try:
        node = rclpy.create_node('rukf_bag_player', context=context)
        return _Player(bag, reader, chosen, settings, node, context).run(scan, progress)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


class _Player:
    """One play of a bag through one node: its publishers, the lock-step estimate listener, the passes."""

    def __init__(self, bag, reader: BagReader, chosen: Sequence[str], settings: PlaySettings, node, context):
        from rclpy.executors import SingleThreadedExecutor
        self.bag, self.reader, self.chosen, self.settings, self.node = bag, reader, chosen, settings, node
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(node)
        self.result = PlayResult()
        self.publishers, self.clock_pub = self._create_publishers()
        self.answered = {}                      # stamps of the samples the live estimator answered
        if settings.lock_step:
            self._listen_to_estimates()
        self.answers = stamp_rules(settings)    # which samples the estimator answers, and when
        self.unanswered_in_row = 0

    def _create_publishers(self):
        from rosgraph_msgs.msg import Clock

        from rukf_ros.nodes.recorder import message_class
        publishers = {}
        for name in self.chosen:
            record = self.reader.metadata.topic(name)
            publishers[name] = self.node.create_publisher(
                message_class(record.type), self.settings.remap.get(name, name), _qos(record))
        clock_pub = None
        if self.settings.publish_clock:
            from rukf_ros.nodes.qos import CLOCK_QOS
            clock_pub = self.node.create_publisher(Clock, self.settings.clock_topic, CLOCK_QOS)
        return publishers, clock_pub

    def _listen_to_estimates(self):
        """Collect the live estimator's outputs (receive time, bytes); note the stamps it answered."""
        from sensor_msgs.msg import JointState

        from rukf_ros.cdr import joint_state as jsc
        from rukf_ros.nodes.qos import DATA_QOS
        settings, result, answered = self.settings, self.result, self.answered
        for topic in (settings.estimate_topic, settings.parameters_topic):
            result.live[topic] = []

            def on_estimate(data, info=None, topic=topic):
                result.live[topic].append((time.monotonic_ns(), bytes(data)))
                if topic == settings.estimate_topic:
                    answered[jsc.decode(data).stamp_ns] = True
            self.node.create_subscription(JointState, topic, on_estimate, DATA_QOS, raw=True)

    def run(self, scan: _BagScan, progress) -> PlayResult:
        settings = self.settings
        self._await_discovery()
        started = time.monotonic()
        done = 0
        while True:
            done = self._play_pass(scan, progress, done)
            self.result.loops += 1
            if not settings.loop or (settings.passes and self.result.loops >= settings.passes):
                break
        self._drain()
        self.result.wall_time = time.monotonic() - started
        return self.result

    def _await_discovery(self):
        """Give discovery a moment (in lock-step: until the estimator listens and answers)."""
        settings = self.settings
        encoder = self.publishers.get(settings.encoder_topic)
        deadline = time.monotonic() + settings.start_delay
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            if settings.lock_step and encoder.get_subscription_count() > 0 \
                    and self.node.count_publishers(settings.estimate_topic) > 0:
                break
        if settings.lock_step and encoder.get_subscription_count() == 0:
            encoder_topic = settings.remap.get(settings.encoder_topic, settings.encoder_topic)
            raise BagError(self.bag, f'lock-step: nothing subscribes to {encoder_topic} '
                                     f'(is the estimator running?)')

    def _play_pass(self, scan: _BagScan, progress, done: int) -> int:
        """One pass over the bag; returns the messages published so far (all passes)."""
        from rukf_ros.cdr import encode_clock
        from rukf_ros.cdr import joint_state as jsc
        settings, result = self.settings, self.result
        wall_start = time.monotonic()
        first_log = None
        last_clock = None
        pending = set()            # topics sent since the last sample (lock-step)
        messages = self.reader.messages(self.chosen)
        if settings.lock_step:
            messages = lock_step_order(messages, settings, scan.commanded, scan.sampled)
        for topic, log_time, data in messages:
            if first_log is None:
                first_log = log_time
            if not settings.lock_step:
                self._pace_until(wall_start + (log_time - first_log) * 1e-9 / settings.rate)
            if self.clock_pub is not None and (last_clock is None or log_time > last_clock):
                self.clock_pub.publish(encode_clock(log_time))
                result.clock_published += 1
                last_clock = log_time
            is_sample = settings.lock_step and topic == settings.encoder_topic
            if is_sample and pending:
                self._settle()
                pending.clear()
            self.publishers[topic].publish(bytes(data))
            result.published[topic] += 1
            done += 1
            if is_sample:
                for action in self.answers.offer(jsc.decode(data).stamp_ns):
                    if action[0] is USE:
                        self._wait_for_answer(action[1])
            elif settings.lock_step:
                pending.add(topic)
            if progress is not None and done % 1000 == 0:
                progress(done, scan.total * (result.loops + 1))
        return done

    def _pace_until(self, target: float):
        """Wait for the wall time ``target``, spinning the node while there is time to."""
        while True:
            left = target - time.monotonic()
            if left <= 0:
                return
            if left > 0.002:
                self.executor.spin_once(timeout_sec=min(left - 0.001, 0.05))
            else:
                time.sleep(left)

    def _settle(self):
        """Give what went out since the last sample (the torque command, sent only after the answer, as in
        the loop) time to be taken by the idle estimator before the sample it must be paired with. DDS
        orders messages per writer only; acknowledgements come too late to wait for."""
        settle_until = time.monotonic() + self.settings.lock_step_settle
        while time.monotonic() < settle_until:
            self.executor.spin_once(timeout_sec=max(0.0, settle_until - time.monotonic()))

    def _wait_for_answer(self, stamp):
        """Wait (at most ``lock_step_timeout``) for the estimate stamped ``stamp``; ten misses in a row end
        the run."""
        settings = self.settings
        if stamp is None:
            return
        wait_until = time.monotonic() + settings.lock_step_timeout
        while stamp not in self.answered and time.monotonic() < wait_until:
            self.executor.spin_once(timeout_sec=0.01)
        if stamp in self.answered:
            self.unanswered_in_row = 0
            return
        self.result.lock_step_timeouts += 1
        self.unanswered_in_row += 1
        if self.unanswered_in_row >= 10:
            raise BagError(self.bag, f'lock-step: {self.unanswered_in_row} samples in a row got no estimate on '
                                     f'{settings.estimate_topic}')

    def _drain(self):
        """Let the last answers arrive and the reliable subscribers acknowledge what went out."""
        from rclpy.duration import Duration
        deadline = time.monotonic() + (0.3 if self.settings.lock_step else 0.05)
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
        for publisher in self.publishers.values():
            publisher.wait_for_all_acked(Duration(seconds=1.0))


def live_differences(reader: BagReader, result: PlayResult, settings: PlaySettings):
    """Compare the live estimates collected in lock-step with the ones recorded in the bag."""
    topics = [t for t in (settings.estimate_topic, settings.parameters_topic) if reader.metadata.topic(t)]
    if not topics:
        return None
    recorded = reader.joint_states(topics)
    live = {t: series_from_messages(t, [d for _, d in result.live.get(t, [])],
                                    [ts for ts, _ in result.live.get(t, [])]) for t in topics}
    return compare(recorded_quantities(live.get(settings.estimate_topic), live.get(settings.parameters_topic),
                                       settings.joint),
                   recorded_quantities(recorded.get(settings.estimate_topic),
                                       recorded.get(settings.parameters_topic), settings.joint))


def record_live(path, result: PlayResult):
    """Write the live estimates collected in lock-step into a new bag (receive times on the wall clock)."""
    from rukf_ros.bag import metadata as md
    from rukf_ros.bag.writer import BagWriter
    with BagWriter(path, custom_data={'recorded_by': 'rukf-bag play --lock-step'}) as writer:
        for topic, items in result.live.items():
            topic_id = writer.add_topic(topic, JOINT_STATE, [md.qos_profile(depth=100)])
            for log_time, data in items:
                writer.write(topic_id, log_time, data)


def main_play(args, progress_bar) -> int:
    """The ``play`` subcommand (arguments from :mod:`rukf_ros.bag_tools.cli`)."""
    settings = PlaySettings(rate=args.rate, loop=args.loop, topics=args.topics, remap=parse_remaps(args.remap),
                            publish_clock=not args.no_clock, clock_topic=args.clock_topic,
                            start_delay=(args.start_delay if args.start_delay is not None
                                         else 15.0 if args.lock_step else 1.0),
                            lock_step=args.lock_step,
                            encoder_topic=args.encoder_topic, torque_topic=args.torque_topic,
                            estimate_topic=args.estimate_topic,
                            lock_step_timeout=args.lock_step_timeout, lock_step_settle=args.lock_step_settle)
    if args.record_estimates and not args.lock_step:
        raise ValueError('--record-estimates needs --lock-step')
    if args.record_estimates and Path(args.record_estimates).exists():
        raise BagError(args.record_estimates, 'exists already')
    with progress_bar(unit='msg', desc='playing') as bar:
        def progress(done, total):
            bar.total = total
            bar.update(done - bar.n)
        result = play(args.bag, settings, progress=progress)
    published = sum(result.published.values())
    print(f'played {args.bag}: {published} messages on {len(result.published)} topics, '
          f'{result.clock_published} /clock, {result.loops} pass(es) in {result.wall_time:.2f} s')
    if settings.lock_step:
        answered = len(result.live.get(settings.estimate_topic, []))
        print(f'  lock-step: {answered} live estimates, {result.lock_step_timeouts} samples unanswered '
              f'within {settings.lock_step_timeout} s')
        differences = live_differences(BagReader(args.bag), result, settings)
        if differences:
            print('  live estimates vs recorded (matched by stamp):')
            print('\n'.join(difference_table(differences)))
        if args.record_estimates:
            record_live(args.record_estimates, result)
            print(f'  live estimates recorded in {args.record_estimates}')
    return 1 if result.lock_step_timeouts else 0
