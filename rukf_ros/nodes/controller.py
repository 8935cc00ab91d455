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

Watchdog (on the node clock, i.e. simulated time under ``use_sim_time``): when the newest estimate
is older than ``stale_timeout`` the controller drops the friction compensation and keeps commanding
PD + feed-forward on the last estimate; past ``zero_torque_timeout`` it commands zero torque. The mode
and how often it engaged are on ``/diagnostics``. Until the first friction estimate arrives the
compensation uses alpha = 0 (none).
"""
import dataclasses
import math
import sys
import time
from typing import Dict, Optional

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

from rukf_ros.cdr import JointStateWriter
from rukf_ros.control.law import COMPENSATION_VELOCITIES, ControllerGains, FrictionCompensatingPD
from rukf_ros.control.reference import PaperReference
from rukf_ros.nodes import diagnostics, topics
from rukf_ros.nodes.base import RukfNode
from rukf_ros.nodes.joint_state import BadMessage, check_joint, decode_joint_state, read_joint_cdr
from rukf_ros.nodes.parameters import ParameterSpec
from rukf_ros.nodes.qos import DATA_QOS
from rukf_ros.nodes.runtime import run_node
from rukf_ros.nodes.topics import JOINT_STATE, Endpoint

NODE_NAME = 'controller'
ALPHA_NAMES = ('alpha0', 'alpha1', 'alpha2')
GAIN_PARAMETERS = ('kp', 'kd', 'torque_limit', 'compensation', 'compensation_velocity',
                   'feedforward')

#: How often an estimate waiting for its friction estimate is looked at (wall s).
ALPHA_WAIT_PERIOD = 0.002

MODE_NORMAL = 'normal'
MODE_NO_COMPENSATION = 'no_compensation'
MODE_ZERO_TORQUE = 'zero_torque'

# Gains default to the core law's (the offline experiment's tuned values), so both loops agree.
_GAINS = ControllerGains()

PARAMETERS = (
    ParameterSpec('joint_name', 'motor_joint', 'joint name in the estimate and the command'),
    ParameterSpec('kp', _GAINS.kp, 'proportional gain (N m/rad)', minimum=0.0, maximum=1e6,
                  runtime=True),
    ParameterSpec('kd', _GAINS.kd, 'derivative gain (N m s/rad)', minimum=0.0, maximum=1e6,
                  runtime=True),
    ParameterSpec('torque_limit', _GAINS.torque_limit, 'symmetric torque saturation (N m)', positive=True,
                  maximum=1e6, runtime=True),
    ParameterSpec('compensation', True, 'add the estimated friction torque', runtime=True),
    ParameterSpec('compensation_velocity', 'estimate', 'velocity at which friction is '
                  'compensated', choices=COMPENSATION_VELOCITIES, runtime=True),
    ParameterSpec('feedforward', True, 'add J * alpha_r', runtime=True),
    ParameterSpec('J', 0.01, 'model moment of inertia for the feed-forward (kg m^2)',
                  positive=True, maximum=1e3),
    ParameterSpec('omega_s', 2.4, 'Stribeck velocity of the compensation model (rad/s); use the '
                  'estimator\'s', positive=True, maximum=1e3),
    ParameterSpec('amplitude', 2.8, 'reference amplitude (rad)', minimum=-1e3, maximum=1e3),
    ParameterSpec('envelope_hz', 0.01, 'reference envelope frequency (Hz)', minimum=0.0,
                  maximum=1e3),
    ParameterSpec('carrier_hz', 1.0, 'reference carrier frequency (Hz)', minimum=0.0, maximum=1e3),
    ParameterSpec('stale_timeout', 0.05, 'estimate age (s) past which friction compensation '
                  'stops', positive=True, maximum=3600.0, runtime=True),
    ParameterSpec('zero_torque_timeout', 0.2, 'estimate age (s) past which the command is zero',
                  positive=True, maximum=3600.0, runtime=True),
    ParameterSpec('alpha_wait', 0.02, 'longest wait (wall s) of an estimate for the friction '
                  'estimate of the same stamp (they travel on different topics)', minimum=0.0,
                  maximum=10.0, runtime=True),
    ParameterSpec('watchdog_period', 0.01, 'watchdog check period (s of the node clock)',
                  positive=True, maximum=10.0),
    ParameterSpec('time_jump_threshold', 0.1, 'an estimate this much (s) before the previous one '
                  'restarts the reference; a smaller step back is dropped', positive=True,
                  maximum=1e6, runtime=True),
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
    return ControllerGains(**{name: values[name] for name in GAIN_PARAMETERS})


def _cross_check(values) -> Optional[str]:
    if values['zero_torque_timeout'] < values['stale_timeout']:
        return "'zero_torque_timeout' must be >= 'stale_timeout'"
    try:
        _gains(values)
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
        self.reference = PaperReference(amplitude=p['amplitude'], envelope_hz=p['envelope_hz'],
                                        carrier_hz=p['carrier_hz'])
        self._build_laws()

        self.alpha_hat = np.zeros(3)
        self.alpha_stamp_ns: Optional[int] = None
        # An estimate waits (at most alpha_wait) for the friction estimate of its own stamp, which
        # travels on another topic: (stamp_ns, theta, omega, wall arrival) or None.
        self.pending = None
        self.wait_for_alpha = True
        self.alpha_unmatched = 0
        self.last_estimate = None          # (stamp_ns, theta, omega)
        self.origin_ns: Optional[int] = None
        self.mode = MODE_NORMAL
        self.mode_engaged = {MODE_NO_COMPENSATION: 0, MODE_ZERO_TORQUE: 0}
        self.watchdog_commands = 0
        self.saturated = 0
        self.law_errors = 0
        self.restarts = 0
        self.last_torque = 0.0
        self.wall_last_input: Optional[float] = None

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

    def apply_parameters(self, changed: Dict[str, object]) -> None:
        if any(name in changed for name in GAIN_PARAMETERS):
            self._build_laws()

    def startup_summary(self) -> str:
        p = self.params
        compensation = f'compensation {"on" if p["compensation"] else "off"}'
        return (f'PD kp {p["kp"]:g} kd {p["kd"]:g}, torque_limit {p["torque_limit"]:g} N m, {compensation}, '
                f'watchdog {p["stale_timeout"]:g}/{p["zero_torque_timeout"]:g} s; {self._topic_summary()}; '
                f'clock: {self.clock_summary()}')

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
        if self.last_estimate is not None:
            step_ns = stamp - self.last_estimate[0]
            if step_ns == 0:
                self.counters.drop(topics.STATE_ESTIMATE, 'duplicate_stamp')
                return
            if step_ns < 0:
                if -step_ns * 1e-9 <= self.params['time_jump_threshold']:
                    self.counters.drop(topics.STATE_ESTIMATE, 'out_of_order')
                    return
                self.origin_ns = None
                self.restarts += 1
                self.get_logger().warning(
                    f'time jumped back by {-step_ns * 1e-9:.3f} s: reference restarted')
        if self.pending is not None:      # its friction estimate never came: serve it now
            self._serve_pending()
        if self.origin_ns is None:
            self.origin_ns = stamp
        self.last_estimate = (stamp, theta, omega)
        self.pending = (stamp, theta, omega, time.monotonic())
        if self.alpha_stamp_ns == stamp or not self.wait_for_alpha:
            self._serve_pending()
        elif self.alpha_timer.is_canceled():
            self.alpha_timer.reset()

    def _serve_pending(self) -> None:
        """Command the pending estimate with the friction estimate of the same stamp if it is in,
        else with the latest one (counted; waiting stops until stamps match again)."""
        stamp, theta, omega, _ = self.pending
        self.pending = None
        self.alpha_timer.cancel()
        matched = self.alpha_stamp_ns == stamp
        self.wait_for_alpha = matched
        self.alpha_unmatched += int(not matched)
        self._command(stamp, stamp, theta, omega, self._mode_for(self._age(stamp)))

    def _on_alpha_timer(self) -> None:
        waited = time.monotonic() - self.pending[3] if self.pending is not None else 0.0
        if self.pending is not None and waited >= self.params['alpha_wait']:
            self._serve_pending()

    def _age(self, stamp_ns: int) -> float:
        return max(0.0, (self.get_clock().now().nanoseconds - stamp_ns) * 1e-9)

    def _mode_for(self, age: float) -> str:
        if age > self.params['zero_torque_timeout']:
            return MODE_ZERO_TORQUE
        if age > self.params['stale_timeout']:
            return MODE_NO_COMPENSATION
        return MODE_NORMAL

    def _set_mode(self, mode: str) -> None:
        if mode != self.mode:
            if mode != MODE_NORMAL:
                self.mode_engaged[mode] += 1
            self.get_logger().warning(f'watchdog: {self.mode} -> {mode}')
            self.mode = mode

    def _command(self, stamp_ns: int, reference_ns: int, theta: float, omega: float,
                 mode: str, answers_estimate: bool = True) -> None:
        """Compute and publish the command for the estimate ``(theta, omega)``, stamped ``stamp_ns``.

        Watchdog commands (``answers_estimate=False``) are counted apart from the commands that answer
        an estimate: after a run they go on to subscribers that have already left, which is no loss.
        """
        self._set_mode(mode)
        t = (reference_ns - self.origin_ns) * 1e-9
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
        if self.last_estimate is None:
            return
        stamp, theta, omega = self.last_estimate
        mode = self._mode_for(self._age(stamp))
        if mode == MODE_NORMAL:
            self._set_mode(mode)
            return
        now = self.get_clock().now().nanoseconds
        self._command(now, now, theta, omega, mode, answers_estimate=False)

    # -- reporting ----------------------------------------------------------------------------
    def _report(self):
        now = time.monotonic()
        since = (now - self.wall_last_input) if self.wall_last_input is not None else math.inf
        age = self._age(self.last_estimate[0]) if self.last_estimate else math.inf
        level, message = diagnostics.OK, 'tracking'
        if self.last_estimate is None:
            level, message = diagnostics.WARN, 'no estimate yet'
        elif self.mode == MODE_NO_COMPENSATION:
            level, message = diagnostics.WARN, 'estimates stale: friction compensation off'
        elif self.mode == MODE_ZERO_TORQUE:
            level, message = diagnostics.ERROR, 'estimates stale: zero torque'
        values = {
            'mode': self.mode,
            'estimate_age': age,
            'time_since_last_input': since,
            'torque': self.last_torque,
            'alpha_hat': ' '.join(f'{a:.6g}' for a in self.alpha_hat),
            'no_compensation_engaged': self.mode_engaged[MODE_NO_COMPENSATION],
            'zero_torque_engaged': self.mode_engaged[MODE_ZERO_TORQUE],
            'watchdog_commands': self.watchdog_commands,
            'alpha_unmatched': self.alpha_unmatched,
            'saturated_commands': self.saturated,
            'law_errors': self.law_errors,
            'reference_restarts': self.restarts,
            'dropped_total': self.counters.dropped_total(),
        }
        values.update({f'dropped {key}': n for key, n in sorted(self.counters.dropped.items())})
        return level, message, values

    def stats(self) -> dict:
        return self.counters.as_dict(self.get_name(), watchdog_commands=self.watchdog_commands,
                                     alpha_unmatched=self.alpha_unmatched,
                                     mode_engaged=dict(self.mode_engaged))


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == '__main__':
    sys.exit(main())
