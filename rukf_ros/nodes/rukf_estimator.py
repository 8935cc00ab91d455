"""rukf_estimator: the UKF/RUKF friction estimator on the encoder and torque-command streams.

For each encoder sample it calls :class:`rukf_ros.motor_estimator.friction_estimator.FrictionEstimator`
(the core; this node holds no estimation maths) with the angle and the torque commanded for the
previous sample, and publishes, stamped with the encoder sample's stamp:

* ``/rukf/friction_parameters``: names ``[alpha0, alpha1, alpha2, alpha0_std, alpha1_std,
  alpha2_std]``, values in ``position``;
* ``/rukf/state_estimate``: names ``[<joint>, <joint>_std]``; position theta/sigma_theta, velocity
  omega/sigma_omega, effort friction torque/sigma;
* optionally (``publish_window``, RUKF only) ``/rukf/smoothed_window``: the fixed-lag smoothed
  window, oldest first, names ``<joint>@-<lag>`` (lag in samples), position theta, velocity omega.

Input policy: malformed messages (NaN/Inf, empty or mismatched arrays, unknown joint) and duplicated
or slightly reordered stamps are dropped and counted by reason on ``/diagnostics`` and in the stats
line. A stamp more than ``time_jump_threshold`` before the previous one (bag restarted, simulation
reset) resets the filter, logged and counted. A gap is bridged by prediction (the process model
sub-steps it), up to ``max_gap``; longer gaps reset the filter.
"""
import math
import sys
import time
from collections import OrderedDict, deque
from typing import Dict, Optional

import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.nodes import diagnostics, topics
from rukf_ros.nodes.diagnostics import DiagnosticsPublisher
from rukf_ros.nodes.cdr import JointStateWriter, read_joint_cdr
from rukf_ros.nodes.joint_state import BadMessage, all_finite
from rukf_ros.nodes.parameters import ParameterSpec, declare_validated
from rukf_ros.nodes.qos import DATA_QOS
from rukf_ros.nodes.runtime import GraphNode, run_node

NODE_NAME = 'rukf_estimator'
ALPHA_NAMES = ('alpha0', 'alpha1', 'alpha2', 'alpha0_std', 'alpha1_std', 'alpha2_std')
#: Torque commands remembered to pair each encoder sample with the command of the sample before it.
TORQUE_HISTORY = 256
#: How often samples waiting for their torque command are looked at (wall s).
DRAIN_PERIOD = 0.002
#: Latencies kept for the percentiles in the stats line (the most recent ones).
LATENCY_SAMPLES = 200_000

#: Parameters that go into FrictionEstimatorConfig under the same name.
CONFIG_PARAMETERS = (
    ParameterSpec('estimator', 'rukf', 'filter', choices=('rukf', 'ukf')),
    ParameterSpec('horizon', 4, 'RUKF horizon h (samples in the window)', minimum=1, maximum=200),
    ParameterSpec('J', 0.01, 'model moment of inertia (kg m^2)', positive=True, maximum=1e3),
    ParameterSpec('omega_s', 2.4, 'Stribeck velocity of the estimator\'s friction basis (rad/s): '
                  '2.4 unbiased, 0.01 biased', positive=True, maximum=1e3),
    ParameterSpec('dt', 1e-3, 'nominal sample time, used for the first sample (s)', positive=True,
                  maximum=1.0),
    ParameterSpec('max_substep', 1e-3, 'process-model integration step over long intervals (s)',
                  positive=True, maximum=1.0),
    ParameterSpec('counts_per_rev', 4096, 'encoder counts per revolution (sets the default '
                  'measurement variance)', minimum=1, maximum=1 << 30),
    ParameterSpec('measurement_variance', 0.0, 'angle measurement variance (rad^2); 0 = the '
                  'encoder quantisation variance', minimum=0.0, maximum=1e3, runtime=True),
    ParameterSpec('angle_noise_density', 1e-8, 'process noise spectral density of the angle '
                  '(rad^2/s)', minimum=0.0, maximum=1e6, runtime=True),
    ParameterSpec('velocity_noise_density', 1e-2, 'process noise spectral density of the velocity '
                  '((rad/s)^2/s)', minimum=0.0, maximum=1e6, runtime=True),
    ParameterSpec('alpha_noise_density', [1e-4, 1e-4, 1e-6], 'process noise spectral densities '
                  'of alpha0, alpha1, alpha2', minimum=0.0, maximum=1e6, length=3, runtime=True),
    ParameterSpec('initial_theta', 0.0, 'initial angle estimate (rad)', minimum=-1e6, maximum=1e6),
    ParameterSpec('initial_omega', 0.0, 'initial velocity estimate (rad/s)', minimum=-1e4,
                  maximum=1e4),
    ParameterSpec('initial_alpha', [0.15, 0.1, 0.01], 'initial friction parameter estimate',
                  minimum=-1e3, maximum=1e3, length=3),
    ParameterSpec('initial_std', [0.01, 0.1, 0.3, 0.2, 0.02], 'initial std of [theta, omega, '
                  'alpha0, alpha1, alpha2]', positive=True, maximum=1e6, length=5),
    ParameterSpec('sigma_alpha', 1.0, 'sigma-point spread alpha (Merwe)', positive=True,
                  maximum=10.0),
    ParameterSpec('sigma_beta', 2.0, 'sigma-point beta (Merwe)', minimum=0.0, maximum=10.0),
    ParameterSpec('sigma_kappa', 0.0, 'sigma-point kappa (Merwe)', minimum=-100.0, maximum=100.0),
)
NOISE_PARAMETERS = ('measurement_variance', 'angle_noise_density', 'velocity_noise_density',
                    'alpha_noise_density')

NODE_PARAMETERS = (
    ParameterSpec('joint_name', 'motor_joint', 'joint name expected in the encoder/torque messages'),
    ParameterSpec('publish_window', False, 'also publish the smoothed window (RUKF only)',
                  runtime=True),
    ParameterSpec('time_jump_threshold', 0.1, 'a stamp this much (s) before the previous one '
                  'resets the filter; a smaller step back is dropped as reordered', positive=True,
                  maximum=1e6, runtime=True),
    ParameterSpec('torque_wait', 0.02, 'longest wait (wall s) of an encoder sample for the torque '
                  'command of the sample before it (they travel on different topics)',
                  minimum=0.0, maximum=10.0, runtime=True),
    ParameterSpec('max_gap', 30.0, 'longest gap (s) bridged by prediction; longer resets',
                  positive=True, maximum=1e6, runtime=True),
    ParameterSpec('diagnostics_period', 1.0, '/diagnostics period (wall s)', positive=True,
                  maximum=60.0, runtime=True),
)


def estimator_config(values) -> FrictionEstimatorConfig:
    """The core configuration from the node's parameter values (ValueError names the field)."""
    mapping = {spec.name: values[spec.name] for spec in CONFIG_PARAMETERS}
    if mapping['measurement_variance'] == 0.0:
        mapping['measurement_variance'] = None
    return FrictionEstimatorConfig.from_mapping(mapping)


def _check_config(values) -> Optional[str]:
    try:
        estimator_config(values)
    except ValueError as exc:
        return str(exc)
    return None


class EstimatorNode(GraphNode):
    NODE_NAME = NODE_NAME
    EVENTS_EXECUTOR = True

    def __init__(self, *, context=None, parameter_overrides=None, cli_args=None):
        super().__init__(NODE_NAME, context=context, parameter_overrides=parameter_overrides,
                         cli_args=cli_args)
        self.params = declare_validated(self, CONFIG_PARAMETERS + NODE_PARAMETERS,
                                        cross_check=_check_config, apply=self._apply)
        self.joint = self.params['joint_name']
        self.config = estimator_config(self.params)
        self.estimator = FrictionEstimator(self.config)

        self.torques: "OrderedDict[int, float]" = OrderedDict()
        self.pending: deque = deque()       # (stamp_ns, angle, wall arrival) not yet processed
        self.wait_for_torque = True
        self.latest_torque = 0.0
        self.last_stamp_ns: Optional[int] = None
        self.epoch_ns: Optional[int] = None   # core stamps are relative to it (float precision)
        self.resets = 0
        self.reconfigurations = 0
        self.torque_unmatched = 0
        self.samples_missed = 0   # by the stamps: intervals longer than the nominal dt
        self.estimates = 0
        self.first_alpha = None      # for the stats line: where the estimate started and ended
        self.last_estimate = None
        self.last_nis = math.nan
        self.nis_window = deque(maxlen=1000)
        # Encoder stamp -> estimate publish, on the node clock (meaningful with wall-clock stamps).
        self.latencies = deque(maxlen=LATENCY_SAMPLES)
        self.wall_last_input: Optional[float] = None
        self.rate_mark = (time.monotonic(), 0)
        self.rate = 0.0

        # Torque subscription first: the command of sample k-1 is sent before encoder sample k, and
        # when both are waiting it is taken first (the bounded wait in _drain covers the rest).
        # Serialized in and out (raw=True, bytes): rclpy's message conversion is most of the cost
        # of a message at 1 kHz (rukf_ros.nodes.cdr).
        self.create_subscription(JointState, topics.TORQUE_COMMAND, self._on_torque, DATA_QOS,
                                 raw=True)
        self.create_subscription(JointState, topics.ENCODER, self._on_encoder, DATA_QOS, raw=True)
        self.friction_writer = JointStateWriter(ALPHA_NAMES, (6, 0, 0))
        self.estimate_writer = JointStateWriter([self.joint, f'{self.joint}_std'], (2, 2, 2))
        self.window_writers: Dict[int, JointStateWriter] = {}   # per window length
        self.friction_pub = self.create_publisher(JointState, topics.FRICTION_PARAMETERS, DATA_QOS)
        self.estimate_pub = self.create_publisher(JointState, topics.STATE_ESTIMATE, DATA_QOS)
        self.window_pub = self.create_publisher(JointState, topics.SMOOTHED_WINDOW, DATA_QOS)
        self.diagnostics = DiagnosticsPublisher(self, self._report, self.params['diagnostics_period'],
                                                self._count_diagnostics)
        # Runs only while a sample waits for its torque command.
        self.drain_timer = self.create_timer(DRAIN_PERIOD, self._on_drain_timer, autostart=False,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))

    # -- parameters ---------------------------------------------------------------------------
    def _apply(self, changed: Dict[str, object]) -> None:
        if 'diagnostics_period' in changed:
            self.diagnostics.set_period(changed['diagnostics_period'])
        noise = {k: v for k, v in changed.items() if k in NOISE_PARAMETERS}
        if noise:
            self._reconfigure_noise()

    def _reconfigure_noise(self) -> None:
        """New noise levels without a restart: the filter continues from its current estimate.

        The estimator is retuned in place: mean, covariance (with its correlations) and window are kept.
        """
        config = estimator_config(self.params)
        self.estimator.retune(config)   # keeps the whole filter state (mean, covariance, window)
        self.config = config
        self.reconfigurations += 1
        self.get_logger().info('noise levels changed; filter continues from its current estimate')

    # -- inputs -------------------------------------------------------------------------------
    def _on_torque(self, data: bytes) -> None:
        self.counters.received[topics.TORQUE_COMMAND] += 1
        try:
            stamp, effort = read_joint_cdr(data, self.joint, ('effort',))
        except BadMessage as bad:
            self.counters.drop(topics.TORQUE_COMMAND, bad.reason)
            return
        self.torques[stamp] = effort
        self.latest_torque = effort
        while len(self.torques) > TORQUE_HISTORY:
            self.torques.popitem(last=False)
        if self.pending:
            self._drain()

    def _reset(self, why: str) -> None:
        self.estimator.reset()
        self.wait_for_torque = True
        self.last_stamp_ns = None
        self.epoch_ns = None
        self.resets += 1
        self.get_logger().warning(f'filter reset: {why}')

    def _on_encoder(self, data: bytes) -> None:
        self.counters.received[topics.ENCODER] += 1
        self.wall_last_input = time.monotonic()
        try:
            stamp, angle = read_joint_cdr(data, self.joint, ('position',))
        except BadMessage as bad:
            self.counters.drop(topics.ENCODER, bad.reason)
            return
        self.pending.append((stamp, angle, self.wall_last_input))
        self._drain()

    def _drain(self) -> None:
        """Process pending encoder samples in order. A sample waits (at most ``torque_wait`` s)
        for the torque command of the sample before it, which travels on another topic and can
        arrive second; once a wait has timed out, samples stop waiting until a command matches
        again (a controller that is not there costs one wait, not one per sample)."""
        while self.pending:
            stamp, angle, arrived = self.pending[0]
            previous = self.last_stamp_ns
            if (previous is not None and previous not in self.torques and self.wait_for_torque
                    and stamp > previous
                    and time.monotonic() - arrived < self.params['torque_wait']):
                if self.drain_timer.is_canceled():
                    self.drain_timer.reset()
                return
            self.pending.popleft()
            self._process(stamp, angle)
        self.drain_timer.cancel()

    def _on_drain_timer(self) -> None:
        self._drain()

    def _process(self, stamp: int, angle: float) -> None:
        previous = self.last_stamp_ns
        if previous is not None:
            step_ns = stamp - previous
            if step_ns == 0:
                self.counters.drop(topics.ENCODER, 'duplicate_stamp')
                return
            if step_ns < 0:
                if -step_ns * 1e-9 <= self.params['time_jump_threshold']:
                    self.counters.drop(topics.ENCODER, 'out_of_order')
                    return
                self._reset(f'time jumped back by {-step_ns * 1e-9:.3f} s')
                previous = None
            elif step_ns * 1e-9 > self.params['max_gap']:
                self._reset(f'gap of {step_ns * 1e-9:.3f} s exceeds max_gap')
                previous = None
            else:
                self.samples_missed += max(0, round(step_ns * 1e-9 / self.config.dt) - 1)
        torque = self.latest_torque
        if previous is not None:
            matched = self.torques.get(previous)
            if matched is None:
                self.torque_unmatched += 1
                self.wait_for_torque = False
            else:
                torque = matched
                self.wait_for_torque = True
        if self.epoch_ns is None:
            self.epoch_ns = stamp
        try:
            with np.errstate(all='ignore'):   # overflow shows up as a non-finite estimate below
                estimate = self.estimator.step((stamp - self.epoch_ns) * 1e-9, angle, torque)
        except ValueError:
            self.counters.drop(topics.ENCODER, 'rejected_by_filter')
            return
        except Exception as exc:  # a message must never take the node down
            self.counters.drop(topics.ENCODER, 'filter_error')
            self._reset(f'filter error ({type(exc).__name__}: {exc})')
            return
        # In the order they go on the wire (state estimate, then friction parameters).
        values = (estimate.theta, estimate.theta_std, estimate.omega, estimate.omega_std,
                  estimate.friction_torque, estimate.friction_std, *estimate.alpha,
                  *estimate.alpha_std)
        if not all_finite(values):
            # Never publish NaN: the filter diverged on this sample; start over.
            self.counters.drop(topics.ENCODER, 'non_finite_estimate')
            self._reset('non-finite estimate')
            return
        self.last_stamp_ns = stamp
        self._publish(stamp, estimate, values)

    # -- outputs ------------------------------------------------------------------------------
    def _publish(self, stamp: int, e, values) -> None:
        """``values``: theta, sigma, omega, sigma, friction torque, sigma, alpha (3), alpha stds (3)."""
        self.friction_pub.publish(self.friction_writer.encode(stamp, *values[6:]))
        self.counters.published[topics.FRICTION_PARAMETERS] += 1
        self.estimate_pub.publish(self.estimate_writer.encode(stamp, *values[:6]))
        self.counters.published[topics.STATE_ESTIMATE] += 1
        self.latencies.append((self.get_clock().now().nanoseconds - stamp) * 1e-9)
        if self.first_alpha is None:
            self.first_alpha = [float(a) for a in e.alpha]
        self.last_estimate = e
        self.estimates += 1
        self.last_nis = e.nis
        if math.isfinite(e.nis):
            self.nis_window.append(e.nis)
        if self.params['publish_window'] and hasattr(self.estimator.filter, 'window'):
            self._publish_window(stamp)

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
        self.counters.published[topics.SMOOTHED_WINDOW] += 1

    # -- reporting ----------------------------------------------------------------------------
    def _count_diagnostics(self) -> None:
        self.counters.published[topics.DIAGNOSTICS] += 1

    def _report(self):
        now = time.monotonic()
        mark_time, mark_count = self.rate_mark
        if now > mark_time:
            self.rate = (self.estimates - mark_count) / (now - mark_time)
        self.rate_mark = (now, self.estimates)
        since = (now - self.wall_last_input) if self.wall_last_input is not None else math.inf
        nis_mean = (sum(self.nis_window) / len(self.nis_window)) if self.nis_window else math.nan
        self.nis_window.clear()
        dropped = self.counters.dropped_total()
        level, message = diagnostics.OK, f'{self.config.estimator} running'
        if self.wall_last_input is None:
            level, message = diagnostics.WARN, 'no encoder input yet'
        elif since > 1.0:
            level, message = diagnostics.WARN, f'no encoder input for {since:.1f} s'
        elif dropped:
            level, message = diagnostics.WARN, f'{dropped} input messages dropped'
        values = {
            'estimator': self.config.estimator,
            'horizon': self.config.horizon if self.config.estimator == 'rukf' else 1,
            'rate_hz': self.rate,
            'estimates': self.estimates,
            'innovation': self._last_innovation(),
            'nis': self.last_nis,
            'nis_mean': nis_mean,
            'covariance_repairs': int(self.estimator.filter.repair_count),
            'resets': self.resets,
            'reconfigurations': self.reconfigurations,
            'torque_unmatched': self.torque_unmatched,
            'samples_missed': self.samples_missed,
            'time_since_last_input': since,
            'dropped_total': dropped,
        }
        values.update({f'dropped {key}': n for key, n in sorted(self.counters.dropped.items())})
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
            final = {'stamp': self.last_estimate.stamp + (self.epoch_ns or 0) * 1e-9,
                     'alpha': [float(a) for a in self.last_estimate.alpha],
                     'alpha_std': [float(a) for a in self.last_estimate.alpha_std],
                     'alpha_first': self.first_alpha}
        return self.counters.as_dict(self.get_name(), resets=self.resets,
                                     estimates=self.estimates, final=final,
                                     latency=self.latency_percentiles(),
                                     torque_unmatched=self.torque_unmatched,
                                     samples_missed=self.samples_missed,
                                     covariance_repairs=int(self.estimator.filter.repair_count))


def main(args=None) -> int:
    return run_node(EstimatorNode, args)


if __name__ == '__main__':
    sys.exit(main())
