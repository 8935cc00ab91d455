"""rukf_estimator: the UKF/RUKF friction estimator on the encoder and torque-command streams.

For each encoder sample it calls :class:`rukf_ros.motor_estimator.friction_estimator.FrictionEstimator`
(the core; this node holds no estimation maths) with the angle and the torque commanded for the
previous sample, and publishes, stamped with the encoder sample's stamp:

* ``/rukf/friction_parameters``: names ``[alpha0, alpha1, alpha2, alpha0_std, alpha1_std,
  alpha2_std]`` (with ``estimate_omega_s`` also ``omega_s, omega_s_std``), values in ``position``; not
  published for an estimate made without a known torque;
* ``/rukf/state_estimate``: names ``[<joint>, <joint>_std]``; position theta/sigma_theta, velocity
  omega/sigma_omega, effort friction torque/sigma;
* optionally (``publish_window``, RUKF only) ``/rukf/smoothed_window``: the fixed-lag smoothed
  window, oldest first, names ``<joint>@-<lag>`` (lag in samples), position theta, velocity omega.

Input policy: malformed messages (NaN/Inf, empty or mismatched arrays, unknown or twice-named joint)
are dropped and counted by reason on ``/diagnostics`` and in the stats line; everything after that
(stamp classes, stray stamps, time jumps and gaps, torque pairing, the NIS gate, resets and the
re-initialisation from the data) is :mod:`rukf_ros.motor_estimator.input_rules`, the same code
``rukf-bag replay`` runs. The diagnostics level follows the filter's health (ERROR while it rejects
samples, WARN when its NIS leaves the chi-square band for long).

When it has fallen behind (a loaded machine, or a stream faster than the filter), an estimate whose sample is
already ``max_publish_age`` old on the node clock is not published (:mod:`rukf_ros.motor_estimator.publish_gate`;
counted ``estimates_not_published``): the backlog drains at the cost of the filter alone instead of flooding
the controller and the drive with estimates too old to act on.

And the node does not go deaf. The executor (rclpy's EventsExecutor) runs its events first in, first out: a
parameter request waits behind every encoder message queued before it. Shedding after the executor is too
late: at 5 kHz on a loaded machine the callbacks alone (decode, checks, the clock) cost more CPU than the node
got, so the queue, and every request's wait, grew without bound. So the node is behind as soon as its input
queues -- a sample ``max_publish_age`` old on arrival, or, after a sample, more input already waiting in the
subscription than one turn of TURN_TIME works off (whatever the stamps' clock; a node that keeps up, lock-step
among them, never finds any waiting). Behind, the node takes the encoder messages off the subscription itself
as they come into a bounded :class:`~rukf_ros.motor_estimator.backlog.Backlog`, undecoded (a take and a stamp
each, at most TURN_TIME per take; the executor's events for them then find nothing), sheds the waiting samples
too old to publish, all but the newest (``samples_shed``; the filter predicts across the gap), and filters in
turns of at most TURN_TIME, at least TURN_REST apart, from the drain timer: requests, ``/diagnostics`` and the
torque input are served between turns. One WARN (throttled) on falling behind, one INFO once caught up (backlog
empty, nothing late for CAUGHT_UP_AFTER). In lock-step (``/clock``) nothing waits and the age is about 0:
nothing is shed, nothing deferred, every estimate goes out, byte for byte as before.
"""
import dataclasses
import math
import sys
import time
from collections import deque

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.qos_overriding_options import QoSOverridingOptions
from sensor_msgs.msg import JointState

from rukf_ros.cdr import JointStateWriter
from rukf_ros.cdr.joint_state import header_stamp
from rukf_ros.motor_estimator import compiled as compiled_core
from rukf_ros.motor_estimator.backlog import Backlog
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.input_rules import InputRules, InputRuleSettings
from rukf_ros.motor_estimator.publish_gate import MAX_PUBLISH_AGE, PublishGate
from rukf_ros.nodes import diagnostics, topics
from rukf_ros.nodes.base import RukfNode
from rukf_ros.nodes.direct_take import take_waiting
from rukf_ros.nodes.joint_state import BadMessage, all_finite, check_joint, decode_joint_state, read_joint_cdr
from rukf_ros.nodes.parameters import ParameterError, ParameterSpec, specs_from_settings
from rukf_ros.nodes.qos import BEST_EFFORT_INPUT_QOS, DATA_QOS, fresh
from rukf_ros.nodes.refusals import LOG_PERIOD, RefusalTracker
from rukf_ros.nodes.runtime import run_node
from rukf_ros.nodes.topics import JOINT_STATE, Endpoint
from rukf_ros.settings import declaration, from_parameters

NODE_NAME = 'rukf_estimator'
TORQUE_SOURCES = ('auto', 'effort', 'command')
#: The subscription profile of the encoder and torque inputs per ``input_qos``.
INPUT_QOS = {'reliable': DATA_QOS, 'best_effort': BEST_EFFORT_INPUT_QOS}
#: Filters with a smoothed window (publish_window).
WINDOW_ESTIMATORS = ('rukf', 'irukf')
ALPHA_NAMES = ('alpha0', 'alpha1', 'alpha2', 'alpha0_std', 'alpha1_std', 'alpha2_std')
#: Appended to ALPHA_NAMES with estimate_omega_s: the Stribeck velocity (rad/s) and its std.
OMEGA_S_NAMES = ('omega_s', 'omega_s_std')
#: estimate_omega_s is refused when the joint moves faster than this many first-guess omega_s at start: the
#: Stribeck hump is only seen in data that pass through low velocities; from a fast start the filter drove
#: omega_s to its lower bound and alpha1 confidently wrong (-2.6 +- 0.2 for a truth of 0).
OMEGA_S_START_FACTOR = 3.0
#: How often samples waiting for their torque command, or a backlog, are looked at (wall s).
DRAIN_PERIOD = 0.002
#: Longest a turn of the filter on a backlog lasts (wall s; at least one sample): the node then yields to the
#: executor, so parameter services, /diagnostics and the other inputs are served between turns.
TURN_TIME = 0.01
#: Behind, a turn starts at least this long after the previous one ended (wall s), and at least as long as
#: that turn lasted (a starved process overruns TURN_TIME several times: 60 ms measured at load 14): the filter
#: takes at most about half of the node's wall time, the other half is slack for requests, timers and intake
#: to catch up after the process was starved of CPU, so that a request does not wait behind a queue.
TURN_REST = 0.01
#: Behind, at most this many encoder messages wait undecoded in the backlog (the oldest are shed beyond it).
BACKLOG_LIMIT = 10_000
#: Behind, a backlog whose newest stamp is at most this old on the node clock (s) is a live stream, late: its
#: samples more than max_publish_age before that newest one are shed even before a stamp was seen on time.
LIVE_WINDOW = 10.0
#: Behind, the node is caught up once its queue is empty and no sample has arrived late for this long (wall s):
#: a node just keeping up, late now and then, stays behind instead of logging caught up / behind every turn.
CAUGHT_UP_AFTER = 1.0
#: Latencies kept for the percentiles in the stats line (the most recent ones).
LATENCY_SAMPLES = 200_000

#: One parameter per FrictionEstimatorConfig field, generated from the field (default, range,
#: description: rukf_ros.settings), under the same name.
CONFIG_PARAMETERS = specs_from_settings(FrictionEstimatorConfig)
#: Settings that may change while running (a new filter continues from the current estimate).
NOISE_PARAMETERS = tuple(spec.name for spec in CONFIG_PARAMETERS if spec.runtime)

NODE_PARAMETERS = (
    ParameterSpec('joint_name', 'motor_joint', 'joint name expected in the encoder/torque messages'),
    ParameterSpec('continuous_joint', False, "the joint's position wraps at +-pi (a continuous joint): each "
                  'angle is unwrapped to the branch nearest the previous one (less than pi per sample), so a wrap '
                  'never resets the filter; the published angle then counts whole turns'),
    ParameterSpec('publish_window', False, 'also publish the smoothed window (irukf and rukf)',
                  runtime=True),
    declaration(InputRuleSettings, 'time_jump_threshold'),
    ParameterSpec('torque_source', 'auto', 'where the torque applied before each sample comes from: effort = the '
                  'effort field of the encoder message (what the drive applied over the interval), command = '
                  'the torque command topic, paired by stamp with the previous sample; auto = effort when the '
                  'encoder message has one for the joint, else command; with effort the command topic is '
                  'not subscribed', choices=TORQUE_SOURCES),
    ParameterSpec('input_qos', 'reliable', 'reliability of the encoder and torque command subscriptions: '
                  'reliable (DATA_QOS: the lock-step graph, nothing lost) or best_effort (BEST_EFFORT_INPUT_QOS: '
                  'matches BEST_EFFORT and RELIABLE publishers, e.g. a robot driver publishing /joint_states with '
                  'the sensor-data profile; may drop under load); qos_overrides.<topic as remapped>.subscription.'
                  '{reliability,history,depth} override it per topic', choices=tuple(INPUT_QOS)),
    ParameterSpec('torque_wait', 0.02, 'longest wait of an encoder sample for the torque '
                  'command of the sample before it (they travel on different topics)', unit='wall s',
                  minimum=0.0, maximum=10.0, runtime=True),
    declaration(InputRuleSettings, 'max_gap'),
    declaration(InputRuleSettings, 'input_period'),
    MAX_PUBLISH_AGE,
    diagnostics.PERIOD_PARAMETER,
)
PARAMETERS = CONFIG_PARAMETERS + NODE_PARAMETERS

PUBLISHES = (
    Endpoint(topics.FRICTION_PARAMETERS, JOINT_STATE, 'DATA_QOS',
             'names alpha0..2, alpha0_std..alpha2_std; values in position'),
    Endpoint(topics.STATE_ESTIMATE, JOINT_STATE, 'DATA_QOS',
             'names [<joint>, <joint>_std]: position theta, velocity omega, effort friction torque '
             '(with their stds)'),
    Endpoint(topics.SMOOTHED_WINDOW, JOINT_STATE, 'DATA_QOS',
             'the fixed-lag smoothed window, oldest first, names <joint>@-<lag>: position theta, '
             'velocity omega', when='publish_window true and estimator irukf or rukf'),
)
SUBSCRIBES = (
    Endpoint(topics.TORQUE_COMMAND, JOINT_STATE, 'DATA_QOS',
             'effort: the commanded torque, paired with the next encoder sample',
             when='torque_source auto or command'),
    Endpoint(topics.ENCODER, JOINT_STATE, 'DATA_QOS', 'position: the encoder angle (rad); effort (optional): '
             'the torque applied over the interval before the sample (N m), see torque_source'),
)


def estimator_config(values) -> FrictionEstimatorConfig:
    """The core configuration from the node's parameter values (ValueError names the field)."""
    return from_parameters(FrictionEstimatorConfig, values)


def _check_config(values) -> str | None:
    try:
        estimator_config(values)
    except ValueError as exc:
        return str(exc)
    return None


class EstimatorNode(RukfNode):
    NODE_NAME = NODE_NAME
    EVENTS_EXECUTOR = True
    PARAMETERS = PARAMETERS
    PUBLISHES = PUBLISHES
    SUBSCRIBES = SUBSCRIBES
    HONOURS_QOS_OVERRIDES = True
    cross_check = staticmethod(_check_config)

    def __init__(self, *, context=None, parameter_overrides=None, cli_args=None):
        super().__init__(context=context, parameter_overrides=parameter_overrides, cli_args=cli_args)
        self.joint = self.params['joint_name']
        self.config = estimator_config(self.params)
        self._prepare_backend()
        self.estimator = FrictionEstimator(self.config)

        self.rules = InputRules(self.estimator, self._rule_settings(), on_drop=self._on_rule_drop,
                                on_reset=self._on_rule_reset)
        self.pending: deque = deque()       # (stamp_ns, angle, applied torque or None, wall arrival)
        self.publish_gate = PublishGate(self.params['max_publish_age'])
        self.reconfigurations = 0
        self.estimates = 0
        self.first_alpha = None      # for the stats line: where the estimate started and ended
        self.last_estimate = None
        self.last_nis = 0.0     # NIS of the last published estimate
        # Encoder stamp -> estimate publish, on the node clock (meaningful with wall-clock stamps).
        self.latencies = deque(maxlen=LATENCY_SAMPLES)
        self.wall_last_input: float | None = None
        self.rate_mark = (time.monotonic(), 0)
        self._skipped_reported = 0   # estimates_not_published at the last report (WARN while it grows)
        self.rate = 0.0
        # Behind: the encoder callback only queues, the drain timer works the backlog off (module docstring).
        self.behind = False
        self.behind_since: float | None = None   # monotonic time the node fell behind
        self.late_at = 0.0               # monotonic time of the latest sample that arrived late
        self.turn_ended = 0.0            # monotonic time the last turn behind ended
        self.turn_rest = TURN_REST       # how long after it the next may start
        self.backlog = Backlog(BACKLOG_LIMIT)   # behind: raw messages taken off the subscription
        self.pending_shed = 0            # decoded samples shed (the backlog counts its own)
        self.shed_reported = 0           # samples_shed at the last diagnostics report

        # Torque subscription first: the command of sample k-1 is sent before encoder sample k, and
        # when both are waiting it is taken first (the bounded wait in _drain covers the rest).
        # With torque_source effort the commands are never used: not subscribing saves a message per
        # sample here and a reader for the controller's writer.
        # Serialized in and out (raw=True, bytes): rclpy's message conversion is most of the cost
        # of a message at 1 kHz (rukf_ros.cdr).
        # Counted and reported under the names as resolved (namespace, remaps): what the user sees.
        self.torque_sub = None
        self.torque_topic = self.resolved(topics.TORQUE_COMMAND)
        if self.params['torque_source'] != 'effort':
            self.torque_sub = self._subscribe(topics.TORQUE_COMMAND, self._on_torque)
        self.encoder_sub = self._subscribe(topics.ENCODER, self._on_encoder)
        self.encoder_topic = self.encoder_sub.topic_name
        self.refusals = RefusalTracker(self.encoder_topic, self.joint, self.params['torque_source'])
        self.friction_withheld = 0     # published estimates whose friction parameters were not (no torque)
        self.effort_not_reported = 0   # auto: messages whose effort for the joint was NaN (command used)
        self.warn_ignored([name for name in self.ignored_parameters if not self.has_parameter(name)])
        self.omega_s_refused = ''   # why estimate_omega_s was refused at start ('' = not refused)
        self.omega_s_checked = False
        self.publish_omega_s = self.config.estimate_omega_s
        friction_names = ALPHA_NAMES + (OMEGA_S_NAMES if self.publish_omega_s else ())
        self.friction_writer = JointStateWriter(friction_names, (len(friction_names), 0, 0))
        self.estimate_writer = JointStateWriter([self.joint, f'{self.joint}_std'], (2, 2, 2))
        self.window_writers: dict[int, JointStateWriter] = {}   # per window length
        self.friction_pub = self.create_publisher(JointState, topics.FRICTION_PARAMETERS, DATA_QOS)
        self.estimate_pub = self.create_publisher(JointState, topics.STATE_ESTIMATE, DATA_QOS)
        self.friction_topic, self.estimate_topic = self.friction_pub.topic_name, self.estimate_pub.topic_name
        self.window_pub = None   # advertised only while publish_window is on (and RUKF)
        self._advertise_window()
        # Runs only while a sample waits for its torque command.
        self.drain_timer = self.create_timer(DRAIN_PERIOD, self._on_drain_timer, autostart=False,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _prepare_backend(self) -> None:
        """Load (or, the first time, compile) the compiled kernels now, before any sample waits for them; say
        which it was. The set-up script compiles them, so a node normally only loads them from the cache."""
        if self.config.backend != 'compiled':
            return
        if not compiled_core.available():
            self.get_logger().warning(f'{compiled_core.unavailable_reason()}: the estimator runs on the numpy '
                                      f'reference path (backend compiled unavailable; several times slower)')
            return
        report = compiled_core.warm_up_report((self.config.estimator,))
        if report.compiled:
            self.get_logger().info(f'compiled the estimation kernels in {report.seconds:.1f} s (first run; '
                                   f'cached from now on)')

    def _subscribe(self, topic: str, callback):
        """A serialized (raw) input subscription with the ``input_qos`` profile, ``qos_overrides`` honoured
        (rclpy declares ``qos_overrides.<resolved topic>.subscription.{history,depth,reliability}``)."""
        profile = fresh(INPUT_QOS[self.params['input_qos']])
        try:
            return self.create_subscription(JointState, topic, callback, profile, raw=True,
                                            qos_overriding_options=QoSOverridingOptions.with_default_policies())
        except Exception as exc:  # noqa: BLE001 -- rclpy raises several types for a bad override
            text = ' '.join(str(exc).split())
            policy = next((p for p in ('reliability', 'history', 'depth') if p in text), '*')
            raise ParameterError(f"invalid parameter 'qos_overrides.{self.resolved(topic)}."
                                 f"subscription.{policy}': {text}") from None

    # -- parameters ---------------------------------------------------------------------------
    def apply_parameters(self, changed: dict[str, object]) -> None:
        if 'publish_window' in changed:
            self._advertise_window()
        if 'max_publish_age' in changed:
            self.publish_gate.configure(changed['max_publish_age'])
        if {'time_jump_threshold', 'max_gap', 'input_period'} & set(changed):
            self.rules.configure(time_jump_threshold=self.params['time_jump_threshold'],
                                 max_gap=self.params['max_gap'], input_period=self.params['input_period'])
        noise = {k: v for k, v in changed.items() if k in NOISE_PARAMETERS}
        if noise:
            self._reconfigure_noise()

    def _advertise_window(self) -> None:
        wanted = self.params['publish_window'] and self.config.estimator in WINDOW_ESTIMATORS
        if wanted and self.window_pub is None:
            self.window_pub = self.create_publisher(JointState, topics.SMOOTHED_WINDOW, DATA_QOS)
        elif not wanted and self.window_pub is not None:
            self.destroy_publisher(self.window_pub)
            self.window_pub = None

    def startup_summary(self) -> str:
        c = self.config
        filter_text = c.estimator
        if c.estimator in WINDOW_ESTIMATORS:
            filter_text += f', horizon {c.horizon}'
        if c.estimator == 'irukf':
            filter_text += f', {c.iterations} iterations'
        return (f'{filter_text}, joint {self.joint!r}; {self._topic_summary()}; '
                f'clock: {self.clock_summary()}')

    def _reconfigure_noise(self) -> None:
        """New noise levels without a restart: the filter continues from its current estimate.

        The estimator is retuned in place: mean, covariance (with its correlations) and window are kept.
        """
        config = estimator_config(self.params)
        if self.omega_s_refused:
            config = dataclasses.replace(config, estimate_omega_s=False)
        self.estimator.retune(config)   # keeps the whole filter state (mean, covariance, window)
        self.config = config
        self.rules.use_estimator(self.estimator)
        self.reconfigurations += 1
        self.get_logger().info('noise levels changed; filter continues from its current estimate')

    # -- inputs -------------------------------------------------------------------------------
    def _rule_settings(self) -> InputRuleSettings:
        return InputRuleSettings(time_jump_threshold=self.params['time_jump_threshold'],
                                 max_gap=self.params['max_gap'], input_period=self.params['input_period'],
                                 continuous=self.params['continuous_joint'])

    def _on_rule_drop(self, reason: str) -> None:
        self.counters.drop(self.encoder_topic, reason)

    def _on_rule_reset(self, cause: str) -> None:
        self.publish_gate.reset()
        detail = f' ({self.rules.last_error})' if cause == 'filter_error' else ''
        self.get_logger().warning(f'filter reset: {cause}{detail}', throttle_duration_sec=1.0)

    @property
    def resets(self) -> int:
        return sum(self.rules.resets.values())

    @property
    def torque_unmatched(self) -> int:
        return self.rules.torque_unmatched

    @property
    def samples_missed(self) -> int:
        return self.rules.samples_missed

    def _on_torque(self, data: bytes) -> None:
        self.counters.received[self.torque_topic] += 1
        try:
            stamp, effort = read_joint_cdr(data, self.joint, ('effort',))
        except BadMessage as bad:
            self.counters.drop(self.torque_topic, bad.reason)
            return
        refused = self.rules.torque(stamp, effort)
        if refused is not None:
            self.counters.drop(self.torque_topic, refused)
        elif self.pending and not self.behind:    # behind, the drain timer's turns take the samples
            self._drain()

    @property
    def samples_shed(self) -> int:
        return self.pending_shed + self.backlog.shed

    def _on_encoder(self, data: bytes) -> None:
        self.counters.received[self.encoder_topic] += 1
        self.wall_last_input = time.monotonic()
        if self.behind or self.backlog:   # it joins the backlog, with those waiting in the subscription
            self.backlog.add(header_stamp(data), data, self.wall_last_input)
            self._take_backlog()
            if not self.behind:   # a short queue behind a sample that waits for its torque command
                self._turn('encoder messages')
            return      # behind: the drain timer's turns filter
        sample = self._accept(data, self.wall_last_input)
        if sample is not None:
            self.pending.append(sample)
            stamp = sample[0]
            if self._late(stamp):
                self.late_at = time.monotonic()
                self._fall_behind(f'encoder sample {(self.get_clock().now().nanoseconds - stamp) * 1e-6:.1f} ms '
                                  'old on arrival')
                self._take_backlog()
                return
            self._drain()
        # More input already waiting (a queue, whatever the stamps' clock): one turn on it, else behind.
        if self._take_backlog():
            self._turn('encoder messages')

    def _turn(self, what: str) -> None:
        """Not behind, with a backlog: one turn on it; the node falls behind if the turn does not finish it."""
        if self._drain(bounded=True):
            self.late_at = time.monotonic()
            self._fall_behind(f'{len(self.pending) + len(self.backlog)} {what} still waiting after a '
                              f'{TURN_TIME * 1e3:g} ms turn')

    def _accept(self, data: bytes, arrived: float):
        """A serialized encoder message as a pending sample ``(stamp, angle, applied, arrived)``, or None
        (refused: counted and reported as a dropped message)."""
        parts = None
        try:
            parts = decode_joint_state(data)
            stamp, angle = check_joint(*parts, self.joint, ('position',))
            applied = self._applied_torque(parts)
        except BadMessage as bad:
            self.counters.drop(self.encoder_topic, bad.reason)
            self.refusals.refused(bad, parts[2] if parts is not None else ())
            if self.refusals.whole_stream:
                self.get_logger().warning(self.refusals.explanation(), throttle_duration_sec=LOG_PERIOD)
            return None
        self.refusals.accepted()
        return stamp, angle, applied, arrived

    def _take_backlog(self) -> int:
        """Take every message waiting in the encoder subscription into the backlog (a take and a stamp each;
        the executor's events for them then find nothing to take), shed what is too old; returns how many.
        Not behind, it finds none (one sample at a time: lock-step, a node keeping up). A take lasts at most
        TURN_TIME too. In the fused loop, which removes the subscription, it finds none."""
        backlog, taken = self.backlog, 0
        for data, _ in take_waiting(self, self.encoder_sub, until=time.monotonic() + TURN_TIME):
            backlog.add(header_stamp(data), data, time.monotonic())
            taken += 1
        if taken:
            self.counters.received[self.encoder_topic] += taken
            self.wall_last_input = time.monotonic()
        newest = backlog.newest_stamp()
        if newest is not None and self._late(newest):
            self.late_at = time.monotonic()
        if self.behind:
            self._shed()
        return taken

    def _late(self, stamp: int) -> bool:
        """Whether a sample shows the node behind: too old to publish on the node clock (rclpy 7.1's
        EventsExecutor cannot pass a raw message's reception time, which would show a queue without a clock)."""
        now = self.get_clock().now().nanoseconds
        gate = self.publish_gate
        return not gate.observe(stamp, now) and gate.on_clock and gate.rule.stale(stamp, now)

    def _fall_behind(self, why: str) -> None:
        self.behind, self.behind_since = True, time.monotonic()
        self.get_logger().warning(
            f'behind: {why}; taking input as it comes, working the backlog off in turns of at '
            f'most {TURN_TIME * 1e3:g} ms, shedding samples older than max_publish_age ({self.samples_shed} '
            'shed so far)', throttle_duration_sec=LOG_PERIOD)
        if self.drain_timer.is_canceled():
            self.drain_timer.reset()

    def _shed(self) -> None:
        """Behind: drop the waiting samples too old to publish, all but the newest (a gap the filter predicts
        across). Too old: stamped more than ``max_publish_age`` before the node clock's now once the stamps are
        seen on it; before that (a node behind from its start, or so starved that no sample reaches it within
        ``max_publish_age``), more than ``max_publish_age`` before the newest waiting stamp if that one is on
        the node clock but late (at most LIVE_WINDOW old). Stamps on another clock (a bag's, a test's from 0)
        shed nothing: every sample is filtered, in turns. ``max_publish_age`` 0: nothing is shed (but beyond
        BACKLOG_LIMIT)."""
        gate, backlog, pending = self.publish_gate, self.backlog, self.pending
        max_age = gate.rule.max_age_ns
        if max_age <= 0:
            return
        now = self.get_clock().now().nanoseconds
        newest = backlog.newest_stamp() if backlog else (pending[-1][0] if pending else None)
        if gate.on_clock:
            cutoff = now - max_age
        elif newest is not None and -max_age <= now - newest <= LIVE_WINDOW * 1e9:
            cutoff = newest - max_age
        else:
            return
        while (len(pending) > 1 or (pending and backlog)) and pending[0][0] < cutoff:
            pending.popleft()
            self.pending_shed += 1
        if not pending:
            backlog.shed_stale(lambda stamp: stamp < cutoff)

    def _next_from_backlog(self) -> bool:
        """Decode backlog messages, oldest first, until one is a pending sample; False once none is left."""
        while self.backlog:
            _, data, arrived = self.backlog.pop()
            sample = self._accept(data, arrived)
            if sample is not None:
                self.pending.append(sample)
                return True
        return False

    def _applied_torque(self, parts) -> float | None:
        """The effort the drive reports for the joint, or None (then the command topic is used). ``effort``
        requires it; ``auto`` takes it when reported: an empty array, or NaN (ros2_control's value for a
        missing interface), means not reported."""
        source = self.params['torque_source']
        if source == 'command' or (source == 'auto' and not parts[5]):
            return None
        try:
            return check_joint(*parts, self.joint, ('effort',))[1]
        except BadMessage as bad:
            if source == 'auto' and bad.reason == 'non_finite' and math.isnan(parts[5][parts[2].index(self.joint)]):
                self.effort_not_reported += 1
                return None
            raise

    def _drain(self, bounded: bool = False) -> bool:
        """Process pending encoder samples in order. A sample waits (at most ``torque_wait`` s)
        for the torque command of the sample before it, which travels on another topic and can
        arrive second; once a wait has timed out, samples stop waiting until a command matches
        again (a controller that is not there costs one wait, not one per sample). Behind (or ``bounded``), a
        turn lasts at most TURN_TIME (at least one sample); what is left is taken by the drain timer's turns.
        Returns whether the turn ran out of time with samples left."""
        start = time.monotonic()
        while self.pending or (self.backlog and self._next_from_backlog()):
            stamp, angle, applied, arrived = self.pending[0]
            if (applied is None and self.rules.awaiting_torque(stamp)
                    and time.monotonic() - arrived < self.params['torque_wait']):
                if self.drain_timer.is_canceled():
                    self.drain_timer.reset()
                return False
            if (bounded or self.behind) and time.monotonic() - start >= TURN_TIME:
                return True      # yield: services, timers and inputs run before the next turn
            self.pending.popleft()
            self._process(stamp, angle, applied)
        if not self.behind:
            self.drain_timer.cancel()
        return False

    def _on_drain_timer(self) -> None:
        if not self.behind:
            self._drain()
            return
        self._take_backlog()     # what waits in the subscription (its events are queued behind this turn)
        if not self.pending and not self.backlog:
            if time.monotonic() - self.late_at >= CAUGHT_UP_AFTER:
                self._catch_up()       # the backlog is worked off and no sample has come late for a while
            return
        start = time.monotonic()
        if start - self.turn_ended < self.turn_rest:
            return
        if self._drain():
            self.late_at = time.monotonic()     # not worked off in a turn: still behind, whatever the clock
        self.turn_ended = time.monotonic()
        self.turn_rest = max(TURN_REST, self.turn_ended - start)

    def _catch_up(self) -> None:
        self.behind = False
        self.drain_timer.cancel()
        self.get_logger().info(f'caught up: behind for {max(0.0, self.late_at - self.behind_since):.1f} s, '
                               f'{self.samples_shed} samples shed so far')

    def _process(self, stamp: int, angle: float, applied: float | None = None) -> None:
        wraps = self.rules.wrap_suspects
        estimates = self.rules.sample(stamp, angle, applied=applied)
        if self.rules.wrap_suspects > wraps:
            self.get_logger().warning(
                f'joint {self.joint!r} stepped by about 2 pi between two samples ({self.rules.wrap_suspects} so '
                'far): if its position wraps at +-pi, set continuous_joint: true', throttle_duration_sec=LOG_PERIOD)
        if self.config.estimate_omega_s and self.rules.start_velocity is not None and not self.omega_s_refused:
            self._check_omega_s_start(self.rules.start_velocity)
        for estimate in estimates:
            if not estimate.torque_known:
                self.get_logger().warning(self._no_torque_text(), throttle_duration_sec=LOG_PERIOD)
            if self.publish_gate.publish(estimate.stamp_ns, self.get_clock().now().nanoseconds):
                self._publish(estimate)
            else:       # behind: computed (the filter has it), too old to be of use downstream
                self._record(estimate)

    def _check_omega_s_start(self, velocity: float) -> None:
        """Refuse estimate_omega_s for this run when the joint was already moving fast at start: continue with
        omega_s fixed at its first guess (a new filter, re-initialised from the data), and say why."""
        if self.omega_s_checked:
            return
        self.omega_s_checked = True
        if abs(velocity) <= OMEGA_S_START_FACTOR * self.config.omega_s:
            return
        self.omega_s_refused = (
            f'estimate_omega_s refused: joint {self.joint!r} was moving at {velocity:.3g} rad/s at start (more '
            f'than {OMEGA_S_START_FACTOR:g} x the first guess omega_s = {self.config.omega_s:g} rad/s); the '
            'Stribeck velocity is only seen in data that pass through low velocities, so omega_s stays fixed at '
            'its first guess (alpha1 is informed only where the joint runs slowly); start with the joint at '
            'rest to estimate it')
        self.get_logger().warning(self.omega_s_refused)
        fixed = dataclasses.replace(self.config, estimate_omega_s=False)
        self.estimator = FrictionEstimator(fixed)
        self.config = fixed
        self.rules.use_estimator(self.estimator)
        self.rules.restart('omega_s_refused')

    # -- outputs ------------------------------------------------------------------------------
    def _publish(self, e) -> None:
        """``e``: an :class:`~rukf_ros.motor_estimator.input_rules.Estimated` (its values an ``EstimateRow``)."""
        stamp, v = e.stamp_ns, e.values
        if e.torque_known:     # without a torque the friction parameters mean nothing: not published
            extra = self.estimator.omega_s_estimate() if self.publish_omega_s else ()
            self.friction_pub.publish(self.friction_writer.encode(stamp, *v.alpha, *v.alpha_std, *extra))
            self.counters.published[self.friction_topic] += 1
        else:
            self.friction_withheld += 1
        self.estimate_pub.publish(self.estimate_writer.encode(stamp, v.theta, v.theta_std, v.omega, v.omega_std,
                                                              v.friction_torque, v.friction_std))
        self.counters.published[self.estimate_topic] += 1
        self.latencies.append((self.get_clock().now().nanoseconds - stamp) * 1e-9)
        self._record(e)
        if self.params['publish_window'] and hasattr(self.estimator.filter, 'window'):
            self._publish_window(stamp)

    def _record(self, e) -> None:
        """Keep the estimate for the stats and diagnostics (published or not)."""
        if self.first_alpha is None:
            self.first_alpha = list(e.values.alpha)
        self.last_estimate = e
        self.estimates += 1
        self.last_nis = e.nis

    def _publish_window(self, stamp: int) -> None:
        means = self.estimator.filter.window().means          # (L, n), oldest first
        if not all_finite(means.ravel().tolist()):
            return
        length = len(means)
        writer = self.window_writers.get(length)
        if writer is None:
            writer = JointStateWriter([f'{self.joint}@-{lag}' for lag in range(length - 1, -1, -1)],
                                      (length, length, 0))
            self.window_writers[length] = writer
        self.window_pub.publish(writer.encode(stamp, *means[:, 0].tolist(),
                                              *means[:, 1].tolist()))
        self.counters.published[self.resolved(topics.SMOOTHED_WINDOW)] += 1

    # -- reporting ----------------------------------------------------------------------------
    def _no_torque_text(self) -> str:
        source = self.params['torque_source']
        effort = 'effort' if source == 'effort' else 'effort (empty or NaN)'
        command = ('' if self.torque_sub is None else
                   f' and no torque command on {self.torque_topic} paired with its samples')
        return (f'no torque for joint {self.joint!r} (torque_source {source}: {self.encoder_topic} reports no '
                f'{effort}{command}): angle and velocity published, friction parameters not')

    def _report(self):
        now = time.monotonic()
        mark_time, mark_count = self.rate_mark
        if now > mark_time:
            self.rate = (self.estimates - mark_count) / (now - mark_time)
        self.rate_mark = (now, self.estimates)
        since = (now - self.wall_last_input) if self.wall_last_input is not None else math.inf
        nis_mean = self.rules.nis_mean
        dropped = self.counters.dropped_total()
        health, problem = self.rules.health()
        interval = self.rules.input_interval
        omega_s, omega_s_std = self.estimator.omega_s_estimate()
        adaptation = self.estimator.alpha_noise_adaptation
        escape = self.estimator.bound_escape
        level, message = diagnostics.OK, f'{self.config.estimator} running'
        last = self.last_estimate
        if self.refusals.whole_stream:
            level, message = diagnostics.ERROR, self.refusals.explanation()
        elif health == 'error':
            level, message = diagnostics.ERROR, problem
        elif self.wall_last_input is None:
            level, message = diagnostics.WARN, 'no encoder input yet'
        elif since > 1.0:
            level, message = diagnostics.WARN, f'no encoder input for {since:.1f} s'
        elif last is not None and not last.torque_known:
            level, message = diagnostics.WARN, self._no_torque_text()
        elif self.omega_s_refused:
            level, message = diagnostics.WARN, self.omega_s_refused
        elif health == 'warn':
            level, message = diagnostics.WARN, problem
        elif dropped:
            level, message = diagnostics.WARN, f'{dropped} input messages dropped'
        elif self.behind or self.samples_shed > self.shed_reported:
            level, message = diagnostics.WARN, (f'behind: {self.samples_shed} samples shed, '
                                                f'{self.publish_gate.skipped} estimates not published so far')
        elif self.publish_gate.skipped > self._skipped_reported:
            level, message = diagnostics.WARN, ('behind: estimates older than max_publish_age not published '
                                                f'({self.publish_gate.skipped} so far)')
        self._skipped_reported = self.publish_gate.skipped
        self.shed_reported = self.samples_shed
        values = {
            'estimator': self.config.estimator,
            'horizon': self.config.horizon if self.config.estimator in WINDOW_ESTIMATORS else 1,
            'rate_hz': self.rate,
            'estimates': self.estimates,
            'innovation': self._last_innovation(),
            'nis': self.last_nis,
            'nis_mean': 0.0 if nis_mean is None else nis_mean,   # over the last nis_samples
            'nis_samples': self.rules.nis_samples,
            'outliers_in_row': self.rules.streak,
            'held': self.rules.held,
            'covariance_repairs': int(self.estimator.filter.repair_count),
            'resets': self.resets,
            'reconfigurations': self.reconfigurations,
            'torque_unmatched': self.torque_unmatched,
            'torque_unknown': self.rules.torque_unknown,
            'effort_not_reported': self.effort_not_reported,
            'friction_withheld': self.friction_withheld,
            'wrap_suspects': self.rules.wrap_suspects,
            'refused_in_row': self.refusals.in_row,
            'omega_s': omega_s,
            'omega_s_std': omega_s_std,
            'omega_s_estimated': self.config.estimate_omega_s,
            # Challengers started off a bound of omega_s, and those that took over (omega_s_escape_trial).
            'omega_s_escape_trials': 0 if escape is None else escape.trials,
            'omega_s_escapes': 0 if escape is None else escape.escapes,
            # The factor on the alpha process noise (alpha_noise_adaptation; 1 when off).
            'alpha_noise_scale': 1.0 if adaptation is None else adaptation.scale,
            'samples_missed': self.samples_missed,
            # The interval samples_missed counts against (learned, or input_period), and its rate.
            'input_period': math.nan if interval is None else interval,
            'input_rate_hz': math.nan if interval is None else 1.0 / interval,
            'time_since_last_input': since,
            'dropped_total': dropped,
            'estimates_not_published': self.publish_gate.skipped,
            'behind': self.behind,
            'samples_shed': self.samples_shed,
            'backlog': len(self.pending) + len(self.backlog),
        }
        values.update({f'dropped {key}': n for key, n in sorted(self.counters.dropped.items())})
        values.update({f'resets {cause}': n for cause, n in sorted(self.rules.resets.items())})
        return level, message, values

    def latency_percentiles(self) -> dict:
        """p50/p99/max of encoder stamp -> estimate publish (s), or {} before any estimate."""
        if not self.latencies:
            return {}
        p50, p99 = np.percentile(np.fromiter(self.latencies, float), [50, 99])
        return {'p50': float(p50), 'p99': float(p99), 'max': float(max(self.latencies)),
                'count': len(self.latencies)}

    def _last_innovation(self) -> float:
        innovation = getattr(self.estimator.filter, 'last_innovation', None)
        if innovation is None or len(innovation) == 0:
            return math.nan
        return float(innovation[0])

    def stats(self) -> dict:
        final = {}
        if self.last_estimate is not None:
            final = {'stamp': self.last_estimate.stamp_ns * 1e-9,
                     'alpha': list(self.last_estimate.values.alpha),
                     'alpha_std': list(self.last_estimate.values.alpha_std),
                     'alpha_first': self.first_alpha}
        return self.counters.as_dict(self.get_name(), resets=self.resets,
                                     estimates=self.estimates, final=final,
                                     latency=self.latency_percentiles(),
                                     torque_unmatched=self.torque_unmatched,
                                     torque_unknown=self.rules.torque_unknown,
                                     samples_missed=self.samples_missed,
                                     estimates_not_published=self.publish_gate.skipped,
                                     samples_shed=self.samples_shed,
                                     reset_causes=dict(self.rules.resets),
                                     covariance_repairs=int(self.estimator.filter.repair_count))


def main(args=None) -> int:
    return run_node(EstimatorNode, args)


if __name__ == '__main__':
    sys.exit(main())
