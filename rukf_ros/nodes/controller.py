"""controller: closes the loop with the core law on the estimate and publishes the torque command.

On each ``/rukf/state_estimate`` it evaluates the reference
(:class:`rukf_ros.control.reference.PaperReference`) at the estimate's time, calls
:class:`rukf_ros.control.law.FrictionCompensatingPD` (PD + feed-forward + friction compensation with
the latest ``/rukf/friction_parameters``, saturated at ``torque_limit``) and publishes

* ``/motor/torque_command``: effort ``[u]``, stamped with the estimate's (= encoder sample's) stamp;
* ``/controller/reference``: position theta_r, velocity omega_r, effort u, same stamp.

Each state estimate is paired with the friction estimate of the same stamp: they travel on two
topics, so the estimate waits at most ``alpha_wait`` for it (then the latest one is used, counted
as ``alpha_unmatched``; waiting stops until stamps match again, so a missing friction topic costs
one wait, not one per sample).

The reference time is the estimate stamp minus the stamp of the first estimate (so a live graph
with wall-clock stamps starts the trajectory at 0 too; on simulated time from 0 the two agree).

Input rules (:mod:`rukf_ros.control.supervisor`; drops are counted by reason on ``/diagnostics``):

* stamps: a repeated stamp is dropped (``duplicate_stamp``), a step back up to
  ``time_jump_threshold`` too (``out_of_order``). A larger step back, or a step forward larger by
  ``time_jump_threshold`` than the node clock's step since the last used estimate, is a jump: it is
  adopted (the reference restarts at 0) once ``jump_confirmations`` consecutive estimates continue
  it; until then they are dropped (``stamp_jump``). One stray stamp (0, 2038) or a second estimator
  on other stamps therefore changes nothing; a stray as the very first estimate (off the node clock, not
  continued by the next) gives way at once to the next estimate on the node clock, where the reference
  starts;
* plausibility: an estimate with ``|theta| > max_angle`` or ``|omega| > max_velocity``, a friction
  estimate outside ``[alpha_min, alpha_max]``, is dropped (``implausible``); the last plausible
  friction estimate stays in use.

Watchdog, on the node clock (simulated time under ``use_sim_time``), from the time since the last
used estimate *arrived* -- never from its stamp: past ``stale_timeout`` the controller drops the
friction compensation and keeps commanding PD + feed-forward on the last estimate; past
``zero_torque_timeout`` it commands zero torque. Coming back is one stage at a time: a fresh
estimate after zero torque gets PD + feed-forward, and compensation returns once estimates have
stayed fresh for ``recovery_time`` (hysteresis). Transitions are logged at most once per
``watchdog_log_period`` (wall s; the others are counted). The mode and how often it engaged are on
``/diagnostics``. Until the first friction estimate arrives the compensation uses alpha = 0 (none).

Estimate age, from the *stamp* (:class:`rukf_ros.control.supervisor.EstimateAge`): an estimate stamped
more than ``max_estimate_age`` before the node clock was computed from a sample the graph has long passed
(a backed-up queue delivers second-old estimates at full rate, which the arrival watchdog takes for
healthy). It is answered with zero torque (stage ``zero_torque``, counted ``stale_estimates``); the way
back is the watchdog's (the next fresh estimate: PD + feed-forward, compensation after ``recovery_time``).
The watchdog's own commands are zero torque too once the last estimate is older than ``max_estimate_age``.
The limit comes from the loop, not from the graph: PD on an estimate older than the loop's delay margin
(:func:`rukf_ros.control.law.delay_margin`, 6.1 ms for the default gains, logged at start-up) oscillates
into saturation, so the default 3 ms plus the sample the command waits stays inside it, and a larger
value is warned about.
In a live graph stamps and node clock are both the wall clock; in lock-step on ``/clock`` the age is
about 0, so nothing changes there. ``max_estimate_age: 0`` turns it off (stamps on another clock).
"""
import dataclasses
import math
import sys
import time
from collections import Counter
from collections.abc import Iterable

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

from rukf_ros.cdr import JointStateWriter
from rukf_ros.control.law import (
    MODEL_INERTIA,
    MODEL_OMEGA_S,
    ControllerGains,
    FrictionCompensatingPD,
    delay_margin,
)
from rukf_ros.control.reference import PaperReference
from rukf_ros.control.supervisor import (
    DUPLICATE,
    IMPLAUSIBLE,
    JUMP_CONFIRMATIONS,
    JUMP_THRESHOLD,
    MAX_ESTIMATE_AGE,
    OUT_OF_ORDER,
    STAGE_NO_COMPENSATION,
    STAGE_NORMAL,
    STAGE_ZERO_TORQUE,
    WATCHDOG_LOG_PERIOD,
    EstimateAge,
    Plausibility,
    StampTimeline,
    ThrottledLog,
    Transition,
    Watchdog,
    WatchdogTimeouts,
)
from rukf_ros.nodes import diagnostics, topics
from rukf_ros.nodes.base import RukfNode
from rukf_ros.nodes.joint_state import BadMessage, check_joint, decode_joint_state, read_joint_cdr
from rukf_ros.nodes.parameters import ParameterSpec, specs_from_settings
from rukf_ros.nodes.qos import DATA_QOS
from rukf_ros.nodes.runtime import run_node
from rukf_ros.nodes.topics import JOINT_STATE, Endpoint
from rukf_ros.settings import declaration, declarations, from_parameters

NODE_NAME = 'controller'
ALPHA_NAMES = ('alpha0', 'alpha1', 'alpha2')
GAIN_PARAMETERS = ControllerGains.field_names()

#: How often an estimate waiting for its friction estimate is looked at (wall s).
ALPHA_WAIT_PERIOD = 0.002
#: No estimate for this long (wall s) after some came: the estimator is silent (died, or the link is down).
#: Wall time, as the watchdog's simulated time stands still when the loop has stopped.
SILENT_AFTER = 1.0

MODE_NORMAL = STAGE_NORMAL
MODE_NO_COMPENSATION = STAGE_NO_COMPENSATION
MODE_ZERO_TORQUE = STAGE_ZERO_TORQUE
WATCHDOG_PARAMETERS = tuple(spec.name for spec in declarations(WatchdogTimeouts))
PLAUSIBILITY_PARAMETERS = tuple(spec.name for spec in declarations(Plausibility))
TIMELINE_PARAMETERS = (JUMP_THRESHOLD.name, JUMP_CONFIRMATIONS.name)

# The core's types declare their fields (default, range, unit, description: rukf_ros.settings): the gains,
# the compensation model, the reference, the watchdog timeouts, the stamp timeline, the estimate age, the log
# throttle and the plausibility ranges are those declarations, so the node and the offline experiment take the
# same values and the core checks the same ranges; the rest are the node's own.
PARAMETERS = (
    ParameterSpec('joint_name', 'motor_joint', 'joint name in the estimate and the command'),
    *specs_from_settings(ControllerGains),
    MODEL_INERTIA,
    MODEL_OMEGA_S,
    *specs_from_settings(PaperReference),
    declaration(WatchdogTimeouts, 'stale_timeout'),
    declaration(WatchdogTimeouts, 'zero_torque_timeout'),
    MAX_ESTIMATE_AGE,
    ParameterSpec('alpha_wait', 0.02, 'longest wait of an estimate for the friction estimate of the same '
                  'stamp (they travel on different topics)', unit='wall s', minimum=0.0, maximum=10.0,
                  runtime=True),
    ParameterSpec('watchdog_period', 0.01, 'watchdog check period on the node clock; at least one sample '
                  'at 1 kHz (a shorter one only spins the CPU)', unit='s', minimum=1e-3, maximum=10.0),
    JUMP_THRESHOLD,
    declaration(WatchdogTimeouts, 'recovery_time'),
    WATCHDOG_LOG_PERIOD,
    JUMP_CONFIRMATIONS,
    *specs_from_settings(Plausibility),
    diagnostics.PERIOD_PARAMETER,
)

PUBLISHES = (
    Endpoint(topics.TORQUE_COMMAND, JOINT_STATE, 'DATA_QOS',
             'effort [u] (N m), stamped with the estimate\'s stamp (watchdog commands: the node clock)'),
    Endpoint(topics.REFERENCE, JOINT_STATE, 'DATA_QOS',
             'position theta_r, velocity omega_r, effort u; same stamp as the command'),
)
SUBSCRIBES = (
    Endpoint(topics.FRICTION_PARAMETERS, JOINT_STATE, 'DATA_QOS',
             'alpha0..2 (position): the friction compensation'),
    Endpoint(topics.STATE_ESTIMATE, JOINT_STATE, 'DATA_QOS',
             'position theta, velocity omega: one command per estimate'),
)


def _gains(values) -> ControllerGains:
    return from_parameters(ControllerGains, values)


def _timeouts(values) -> WatchdogTimeouts:
    return from_parameters(WatchdogTimeouts, values)


def _plausibility(values) -> Plausibility:
    return from_parameters(Plausibility, values)


def _cross_check(values) -> str | None:
    # The rules between parameters (zero_torque_timeout >= stale_timeout, alpha_min <= alpha_max) are the core
    # types' own: each is written once, in the dataclass that needs it.
    try:
        _gains(values)
        _timeouts(values)
        _plausibility(values)
    except ValueError as exc:
        return str(exc)
    return None


class ControllerNode(RukfNode):
    NODE_NAME = NODE_NAME
    EVENTS_EXECUTOR = True
    PARAMETERS = PARAMETERS
    PUBLISHES = PUBLISHES
    SUBSCRIBES = SUBSCRIBES
    cross_check = staticmethod(_cross_check)

    def __init__(self, *, context=None, parameter_overrides=None, cli_args=None):
        super().__init__(context=context, parameter_overrides=parameter_overrides, cli_args=cli_args)
        p = self.params
        self.joint = p['joint_name']
        self.reference = from_parameters(PaperReference, p)
        self._build_laws()
        self._warn_if_past_the_delay_margin()

        self.alpha_hat = np.zeros(3)
        self.alpha_stamp_ns: int | None = None
        # An estimate waits (at most alpha_wait) for the friction estimate of its own stamp, which
        # travels on another topic: (stamp_ns, theta, omega, wall arrival) or None.
        self.pending = None
        self.wait_for_alpha = True
        self.alpha_unmatched = 0
        # The last used estimate: (stamp_ns, reference time s, theta, omega).
        self.last_estimate = None
        self.timeline = StampTimeline(p['time_jump_threshold'], p['jump_confirmations'])
        self.supervisor = Watchdog(_timeouts(p))
        self.estimate_age = EstimateAge(p['max_estimate_age'])
        self.last_estimate_stale = False   # the latest used estimate was older than max_estimate_age
        self.plausibility = _plausibility(p)
        self.transition_log = ThrottledLog(p['watchdog_log_period'])
        self.restart_log = ThrottledLog(p['watchdog_log_period'])
        self.used = Counter()              # per topic: received = used + dropped
        # The estimate counts at the last /diagnostics report (each report judges what came since).
        self._reported = {'received': 0, 'used': 0, 'stale': 0, 'dropped': Counter()}
        self.friction_implausible = False  # the latest friction estimate was out of range
        self.watchdog_commands = 0
        self.saturated = 0
        self.law_errors = 0
        self.last_torque = 0.0
        self.wall_last_input: float | None = None

        # Friction parameters first: the estimator sends them just before the state estimate.
        # Serialized in and out (raw=True, bytes): rclpy's message conversion is most of the cost
        # of a message at 1 kHz (rukf_ros.cdr).
        self.create_subscription(JointState, topics.FRICTION_PARAMETERS, self._on_friction,
                                 DATA_QOS, raw=True)
        self.create_subscription(JointState, topics.STATE_ESTIMATE, self._on_estimate, DATA_QOS,
                                 raw=True)
        self.command_writer = JointStateWriter([self.joint], (0, 0, 1))
        self.reference_writer = JointStateWriter([self.joint], (1, 1, 1))
        self.command_pub = self.create_publisher(JointState, topics.TORQUE_COMMAND, DATA_QOS)
        self.reference_pub = self.create_publisher(JointState, topics.REFERENCE, DATA_QOS)
        self.watchdog = self.create_timer(p['watchdog_period'], self._on_watchdog)
        self.alpha_timer = self.create_timer(ALPHA_WAIT_PERIOD, self._on_alpha_timer,
                                             autostart=False,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))

    # -- parameters ---------------------------------------------------------------------------
    def _build_laws(self) -> None:
        gains = _gains(self.params)
        self.law = FrictionCompensatingPD(gains, J=self.params['J'], omega_s=self.params['omega_s'])
        self.law_without_compensation = FrictionCompensatingPD(
            dataclasses.replace(gains, compensation=False), J=self.params['J'],
            omega_s=self.params['omega_s'])

    def apply_parameters(self, changed: dict[str, object]) -> None:
        if any(name in changed for name in GAIN_PARAMETERS):
            self._build_laws()
        if any(name in changed for name in WATCHDOG_PARAMETERS):
            self.supervisor.timeouts = _timeouts(self.params)
        if any(name in changed for name in PLAUSIBILITY_PARAMETERS):
            self.plausibility = _plausibility(self.params)
        if any(name in changed for name in TIMELINE_PARAMETERS):
            self.timeline.configure(self.params['time_jump_threshold'],
                                    self.params['jump_confirmations'])
        if 'max_estimate_age' in changed:
            self.estimate_age = EstimateAge(changed['max_estimate_age'])
        if 'max_estimate_age' in changed or any(name in changed for name in ('kp', 'kd', 'J')):
            self._warn_if_past_the_delay_margin()
        if 'watchdog_log_period' in changed:
            self.transition_log.period_s = self.restart_log.period_s = changed['watchdog_log_period']

    def startup_summary(self) -> str:
        p = self.params
        compensation = f'compensation {"on" if p["compensation"] else "off"}'
        return (f'PD kp {p["kp"]:g} kd {p["kd"]:g} (delay margin {self._delay_margin() * 1e3:.3g} ms), '
                f'torque_limit {p["torque_limit"]:g} N m, {compensation}, '
                f'watchdog {p["stale_timeout"]:g}/{p["zero_torque_timeout"]:g} s, max_estimate_age '
                f'{p["max_estimate_age"]:g} s; {self._topic_summary()}; '
                f'clock: {self.clock_summary()}')

    def _delay_margin(self) -> float:
        return delay_margin(self.params['kp'], self.params['kd'], self.params['J'])

    def _warn_if_past_the_delay_margin(self) -> None:
        age, margin = self.params['max_estimate_age'], self._delay_margin()
        if age == 0 or age >= margin:
            limit = 'off' if age == 0 else f'{age * 1e3:g} ms'
            self.get_logger().warning(
                f'max_estimate_age {limit} is not inside the delay margin of the PD loop ({margin * 1e3:.3g} ms '
                f'for kp {self.params["kp"]:g}, kd {self.params["kd"]:g}, J {self.params["J"]:g}): if the graph '
                f'falls behind, PD on estimates that old oscillates into saturation')

    # -- state the node hands to the supervisor -------------------------------------------------
    @property
    def mode(self) -> str:
        return self.supervisor.stage

    @property
    def mode_engaged(self) -> dict[str, int]:
        return dict(self.supervisor.engaged)

    @property
    def restarts(self) -> int:
        return self.timeline.restarts

    def _now(self) -> int:
        return self.get_clock().now().nanoseconds

    def _log_transitions(self, transitions: Iterable[Transition]) -> None:
        for old, new in transitions:
            line = self.transition_log.note(f'watchdog: {old} -> {new}', time.monotonic())
            if line is not None:
                self.get_logger().warning(line)

    # -- inputs -------------------------------------------------------------------------------
    def _on_friction(self, data: bytes) -> None:
        self.counters.received[topics.FRICTION_PARAMETERS] += 1
        try:
            message = decode_joint_state(data)
            readings = [check_joint(*message, name, ('position',)) for name in ALPHA_NAMES]
            stamp, alpha = readings[0][0], [value for _, value in readings]
        except BadMessage as bad:
            self.counters.drop(topics.FRICTION_PARAMETERS, bad.reason)
            return
        self.friction_implausible = self.plausibility.friction(alpha) is not None
        if self.friction_implausible:
            self.counters.drop(topics.FRICTION_PARAMETERS, IMPLAUSIBLE)
            return
        self.used[topics.FRICTION_PARAMETERS] += 1
        self.alpha_hat = np.array(alpha)
        self.alpha_stamp_ns = stamp
        if self.pending is not None and stamp >= self.pending[0]:
            self._serve_pending()

    def _on_estimate(self, data: bytes) -> None:
        self.counters.received[topics.STATE_ESTIMATE] += 1
        self.wall_last_input = time.monotonic()
        try:
            stamp, theta, omega = read_joint_cdr(data, self.joint, ('position', 'velocity'))
        except BadMessage as bad:
            self.counters.drop(topics.STATE_ESTIMATE, bad.reason)
            return
        if self.plausibility.state(theta, omega) is not None:
            self.counters.drop(topics.STATE_ESTIMATE, IMPLAUSIBLE)
            return
        now = self._now()
        admission = self.timeline.admit(stamp, now, on_clock=self.estimate_age.on_clock(stamp, now))
        if not admission.used:
            self.counters.drop(topics.STATE_ESTIMATE, admission.verdict)
            return
        self.used[topics.STATE_ESTIMATE] += 1
        if admission.restarted:
            line = self.restart_log.note('estimate stamps jumped: reference restarted',
                                         time.monotonic())
            if line is not None:
                self.get_logger().warning(line)
        if self.pending is not None:      # its friction estimate never came: serve it now
            self._serve_pending()
        self.last_estimate_stale = self.estimate_age.stale(stamp, now)
        if self.last_estimate_stale:
            # Computed from a sample the graph has long passed (a backed-up queue): zero torque, not PD on
            # old data. Answered at once, without waiting for its friction estimate (not needed for zero).
            self._log_transitions(self.supervisor.on_stale_estimate(now))
            self._command(stamp, admission.reference_s, theta, omega, MODE_ZERO_TORQUE)
            return
        self._log_transitions(self.supervisor.on_estimate(now))
        self.last_estimate = (stamp, admission.reference_s, theta, omega)
        self.pending = (stamp, admission.reference_s, theta, omega, time.monotonic())
        if self.alpha_stamp_ns == stamp or not self.wait_for_alpha:
            self._serve_pending()
        elif self.alpha_timer.is_canceled():
            self.alpha_timer.reset()

    def _serve_pending(self) -> None:
        """Command the pending estimate with the friction estimate of the same stamp if it is in,
        else with the latest one (counted; waiting stops until stamps match again)."""
        stamp, reference_s, theta, omega, _ = self.pending
        self.pending = None
        self.alpha_timer.cancel()
        matched = self.alpha_stamp_ns == stamp
        self.wait_for_alpha = matched
        self.alpha_unmatched += int(not matched)
        self._command(stamp, reference_s, theta, omega, self.supervisor.stage)

    def _on_alpha_timer(self) -> None:
        waited = time.monotonic() - self.pending[4] if self.pending is not None else 0.0
        if self.pending is not None and waited >= self.params['alpha_wait']:
            self._serve_pending()

    def _command(self, stamp_ns: int, t: float, theta: float, omega: float,
                 mode: str, answers_estimate: bool = True) -> None:
        """Publish the command for the estimate ``(theta, omega)`` at reference time ``t`` (s),
        stamped ``stamp_ns``, in watchdog stage ``mode``.

        Watchdog commands (``answers_estimate=False``) are counted apart from the commands that answer
        an estimate: after a run they go on to subscribers that have already left, which is no loss.
        """
        ref = self.reference.evaluate(t)
        theta_r, omega_r, alpha_r = float(ref.theta), float(ref.omega), float(ref.alpha)
        if mode == MODE_ZERO_TORQUE:
            torque = 0.0
        else:
            law = self.law if mode == MODE_NORMAL else self.law_without_compensation
            try:
                output = law.torque(theta_r, omega_r, alpha_r, theta, omega, self.alpha_hat)
                torque = output.torque
                self.saturated += int(output.saturated)
            except ValueError as exc:   # inputs are checked on arrival; this is a last resort
                self.law_errors += 1
                self.get_logger().error(f'control law refused its inputs ({exc}): zero torque')
                torque = 0.0
        if not math.isfinite(torque):   # cannot happen with finite inputs; never send it anyway
            torque = 0.0
        self.last_torque = torque
        self.command_pub.publish(self.command_writer.encode(stamp_ns, torque))
        if answers_estimate:
            self.counters.published[topics.TORQUE_COMMAND] += 1
        else:
            self.watchdog_commands += 1
        self.reference_pub.publish(self.reference_writer.encode(stamp_ns, theta_r, omega_r, torque))
        self.counters.published[topics.REFERENCE] += 1

    def _on_watchdog(self) -> None:
        now = self._now()
        self._log_transitions(self.supervisor.check(now))
        if self.last_estimate is None or not self.supervisor.stale(now):
            return
        # Stamped and timed on the node clock: the reference runs on from the last estimate's time.
        stamp, reference_s, theta, omega = self.last_estimate
        mode = self.supervisor.stage
        if self.estimate_age.stale(stamp, now):   # PD on an estimate older than max_estimate_age: no, zero torque
            mode = MODE_ZERO_TORQUE
        self._command(now, reference_s + self.supervisor.age(now), theta, omega, mode, answers_estimate=False)

    # -- reporting ----------------------------------------------------------------------------
    def _estimate_status(self, since: float):
        """``(level, message)`` about the estimate stream itself since the last report, or None if nothing is
        wrong with it: never any, silent, stale on arrival, all refused, duplicated or reordered."""
        topic = self.resolved(topics.STATE_ESTIMATE)
        prefix = topics.STATE_ESTIMATE + ':'
        dropped = Counter({key[len(prefix):]: n for key, n in self.counters.dropped.items() if key.startswith(prefix)})
        received = self.counters.received[topics.STATE_ESTIMATE]
        new = (received - self._reported['received'], self.used[topics.STATE_ESTIMATE] - self._reported['used'],
               self.supervisor.stale_estimates - self._reported['stale'], dropped - self._reported['dropped'])
        self._reported = {'received': received, 'used': self.used[topics.STATE_ESTIMATE],
                          'stale': self.supervisor.stale_estimates, 'dropped': dropped}
        new_received, new_used, new_stale, new_dropped = new
        if received == 0:
            return diagnostics.WARN, f'no estimate yet on {topic}'
        if since > SILENT_AFTER:
            return diagnostics.ERROR, (f'estimator silent: no estimate on {topic} for {since:.1f} s (wall); '
                                       f'last commanded {self.last_torque:.3g} N m')
        if new_stale and new_stale >= new_used:
            return diagnostics.ERROR, (
                f'estimates stale on arrival: {new_stale} of {new_used} since the last report older than '
                f'max_estimate_age {self.params["max_estimate_age"]:g} s on the node clock (clock: '
                f'{self.clock_summary()}): zero torque; do estimator and controller share use_sim_time?')
        if new_received and not new_used:
            reasons = ', '.join(f'{n} {reason}' for reason, n in new_dropped.most_common())
            return diagnostics.ERROR, f'every estimate refused since the last report ({reasons or "none used"})'
        repeated = new_dropped[DUPLICATE] + new_dropped[OUT_OF_ORDER]
        if repeated:
            publishers = self.count_publishers(topic)
            return diagnostics.WARN, (
                f'{new_dropped[DUPLICATE]} duplicate_stamp and {new_dropped[OUT_OF_ORDER]} out_of_order estimates '
                f'dropped since the last report: {publishers} publishers on {topic}'
                + (' (more than one estimator?)' if publishers > 1 else ''))
        if self.last_estimate is None and not self.last_estimate_stale:
            return diagnostics.WARN, 'no estimate used yet'
        return None

    def _report(self):
        now = time.monotonic()
        since = (now - self.wall_last_input) if self.wall_last_input is not None else math.inf
        age = self.supervisor.age(self._now())
        level, message = diagnostics.OK, 'tracking'
        stream = self._estimate_status(since)
        if stream is not None:
            level, message = stream
        elif self.mode == MODE_NO_COMPENSATION and not self.supervisor.stale(self._now()):
            level, message = diagnostics.WARN, 'estimates fresh again: friction compensation ' \
                'back after recovery_time'
        elif self.mode == MODE_NO_COMPENSATION:
            level, message = diagnostics.WARN, 'estimates stale: friction compensation off'
        elif self.mode == MODE_ZERO_TORQUE and self.last_estimate_stale:
            level, message = diagnostics.ERROR, 'estimates older than max_estimate_age: zero torque'
        elif self.mode == MODE_ZERO_TORQUE:
            level, message = diagnostics.ERROR, 'estimates stale: zero torque'
        elif self.friction_implausible:
            level, message = diagnostics.WARN, 'friction estimates implausible: the last ' \
                'plausible one is used'
        values = {
            'mode': self.mode,
            'estimate_age': age,
            'time_since_last_input': since,
            'torque': self.last_torque,
            'alpha_hat': ' '.join(f'{a:.6g}' for a in self.alpha_hat),
            'no_compensation_engaged': self.mode_engaged[MODE_NO_COMPENSATION],
            'zero_torque_engaged': self.mode_engaged[MODE_ZERO_TORQUE],
            'watchdog_commands': self.watchdog_commands,
            'stale_estimates': self.supervisor.stale_estimates,
            'alpha_unmatched': self.alpha_unmatched,
            'saturated_commands': self.saturated,
            'law_errors': self.law_errors,
            'reference_restarts': self.restarts,
            'watchdog_log_held_back': self.transition_log.held_back,
            'estimates_used': self.used[topics.STATE_ESTIMATE],
            'friction_estimates_used': self.used[topics.FRICTION_PARAMETERS],
            'dropped_total': self.counters.dropped_total(),
        }
        values.update({f'dropped {key}': n for key, n in sorted(self.counters.dropped.items())})
        return level, message, values

    def stats(self) -> dict:
        return self.counters.as_dict(self.get_name(), watchdog_commands=self.watchdog_commands,
                                     stale_estimates=self.supervisor.stale_estimates,
                                     alpha_unmatched=self.alpha_unmatched,
                                     mode_engaged=dict(self.mode_engaged), used=dict(self.used))


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    sys.exit(main())
