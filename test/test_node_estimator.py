"""rukf_estimator in-process: it publishes exactly what the core estimator computes for the same
samples (stamps, labels, torque pairing), drops and counts bad input, resets on a backward time
jump, bridges gaps, survives bursts, reports on /diagnostics, takes runtime noise changes."""
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.parameter import Parameter
from ros_helpers import Probe, diagnostic_values, encoder_msg, finite_message, overrides, stamp_of, torque_msg
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.input_rules import InputRules
from rukf_ros.nodes import topics
from rukf_ros.nodes.joint_state import joint_state, ns_to_time, stamp_ns
from rukf_ros.nodes.parameters import ParameterError
from rukf_ros.nodes.qos import CLOCK_QOS
from rukf_ros.nodes.rukf_estimator import ALPHA_NAMES, EstimatorNode

DT = 1e-3
ENCODER_DROP = topics.ENCODER + ':'


def _trajectory(samples: int, t0: float = 0.0):
    """Stamps, encoder angles and the torque applied after each sample, from the plant."""
    plant = MotorPlant(MotorParameters(), substep=1e-4)
    encoder = Encoder(4096)
    stamps, angles, torques = [], [], []
    for k in range(samples):
        stamps.append(t0 + k * DT)
        angles.append(float(encoder.measure(plant.theta)))
        torques.append(0.9 * math.sin(2 * math.pi * k / 150.0))
        plant.advance(torques[-1], DT)
    return stamps, angles, torques


class Harness:
    def __init__(self, context, **params):
        self.node = EstimatorNode(context=context, parameter_overrides=overrides(**params))
        self.probe = Probe(context, self.node)
        self.encoder = self.probe.publisher(topics.ENCODER, JointState)
        self.torque = self.probe.publisher(topics.TORQUE_COMMAND, JointState)
        self.estimates = self.probe.collect(topics.STATE_ESTIMATE, JointState)
        self.friction = self.probe.collect(topics.FRICTION_PARAMETERS, JointState)
        self.window = self.probe.collect(topics.SMOOTHED_WINDOW, JointState)
        self.diagnostics = self.probe.collect(topics.DIAGNOSTICS, DiagnosticArray)
        self.probe.wait_for_match(topics.ENCODER)
        self.probe.wait_for_match(topics.TORQUE_COMMAND)
        assert self.probe.spin_until(
            lambda: self.node.estimate_pub.get_subscription_count() >= 1
            and self.node.friction_pub.get_subscription_count() >= 1)

    def send(self, msg, torque=None, expect_estimate=True):
        """Send (torque command, then) encoder message; spin until it is processed."""
        if torque is not None:
            before_t = self.node.counters.received[topics.TORQUE_COMMAND]
            self.torque.publish(torque)
            assert self.probe.spin_until(
                lambda: self.node.counters.received[topics.TORQUE_COMMAND] > before_t)
        before = self.node.counters.received[topics.ENCODER]
        count, friction_count = len(self.estimates), len(self.friction)
        self.encoder.publish(msg)
        assert self.probe.spin_until(lambda: self.node.counters.received[topics.ENCODER] > before)
        if expect_estimate:
            assert self.probe.spin_until(
                lambda: len(self.estimates) > count and len(self.friction) > friction_count)
        else:
            self.probe.spin_for(0.02)
            assert len(self.estimates) == count

    def close(self):
        self.probe.close()


@pytest.fixture
def harness_factory(ros_context):
    made = []

    def make(**params):
        made.append(Harness(ros_context, **params))
        return made[-1]

    yield make
    for h in made:
        h.close()


def _core(estimator=FrictionEstimatorConfig().estimator):
    return FrictionEstimator(FrictionEstimatorConfig(estimator=estimator))


@pytest.mark.parametrize('estimator', ['irukf', 'rukf', 'ukf'])
def test_publishes_what_the_core_estimator_computes(harness_factory, estimator):
    h = harness_factory(estimator=estimator)
    stamps, angles, torques = _trajectory(120, t0=2.0)
    core = _core(estimator)
    expected = []
    previous_torque = 0.0
    for k, (t, y) in enumerate(zip(stamps, angles)):
        # The node pairs sample k with the command stamped at sample k-1.
        h.send(encoder_msg(t, y), torque=torque_msg(stamps[k - 1], torques[k - 1]) if k else None)
        expected.append(core.step(t - stamps[0], y, previous_torque))
        previous_torque = torques[k]
    assert len(h.estimates) == len(h.friction) == 120
    for msg, alpha_msg, e, t in zip(h.estimates, h.friction, expected, stamps):
        assert stamp_ns(msg.header.stamp) == stamp_ns(alpha_msg.header.stamp) == stamp_of(t)
        assert list(msg.name) == ['motor_joint', 'motor_joint_std']
        np.testing.assert_allclose(msg.position, [e.theta, e.theta_std], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(msg.velocity, [e.omega, e.omega_std], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(msg.effort, [e.friction_torque, e.friction_std], rtol=1e-9,
                                   atol=1e-12)
        assert tuple(alpha_msg.name) == ALPHA_NAMES
        np.testing.assert_allclose(alpha_msg.position, [*e.alpha, *e.alpha_std], rtol=1e-9,
                                   atol=1e-12)
    assert h.node.torque_unmatched == 0 and h.node.counters.dropped_total() == 0


def test_input_handed_over_in_process_takes_nothing_from_the_removed_subscription(harness_factory):
    # The fused layout removes the encoder subscription and hands each message to the callback itself; a node that
    # then looks for waiting input (as it does behind) must find none there, not use the destroyed handle
    # (beside two CPU hogs that ended the fused loop: InvalidHandle).
    h = harness_factory()
    h.node.destroy_subscription(h.node.encoder_sub)
    h.node.behind = True
    assert h.node._take_backlog() == 0


def test_the_alpha_noise_adaptation_runs_in_the_node_and_reports_its_scale(harness_factory):
    # A wrong friction basis (omega_s 0.01) and a short time constant, so that the scale moves within the run:
    # the node publishes what the core with the same settings computes, and /diagnostics carries the scale.
    settings = dict(omega_s=0.01, alpha_noise_adaptation=0.05)
    h = harness_factory(diagnostics_period=0.05, **settings)
    core = FrictionEstimator(FrictionEstimatorConfig(**settings))
    stamps, angles, torques = _trajectory(150, t0=2.0)
    previous_torque, expected = 0.0, []
    for k, (t, y) in enumerate(zip(stamps, angles)):
        h.send(encoder_msg(t, y), torque=torque_msg(stamps[k - 1], torques[k - 1]) if k else None)
        expected.append(core.step(t - stamps[0], y, previous_torque))
        previous_torque = torques[k]
    scale = core.alpha_noise_adaptation.scale
    assert scale > 1.0                                   # the adaptation acted on this input
    for msg, e in zip(h.friction, expected):
        np.testing.assert_allclose(msg.position, [*e.alpha, *e.alpha_std], rtol=1e-9, atol=1e-12)

    def scale_reported():
        values = [diagnostic_values(a, 'rukf_estimator') for a in h.diagnostics]
        return any(v is not None and v.get('alpha_noise_scale') == f'{scale:.6g}' for v in values)

    assert h.probe.spin_until(scale_reported)


def test_behind_every_sample_is_processed_but_old_estimates_are_not_published(harness_factory):
    # A backed-up estimator on the node clock (here /clock): samples 1 s old are filtered (the filter needs
    # them) but their estimates are not passed on; the next sample on the clock is published, and it is the
    # estimate of a filter that has seen every sample in order.
    h = harness_factory(use_sim_time=True, diagnostics_period=0.05)
    clock = h.probe.publisher(topics.CLOCK, Clock, qos=CLOCK_QOS)
    h.probe.wait_for_match(topics.CLOCK)

    def set_clock(seconds):
        clock.publish(Clock(clock=ns_to_time(stamp_of(seconds))))
        assert h.probe.spin_until(lambda: h.node.get_clock().now().nanoseconds == stamp_of(seconds))

    stamps, angles, torques = _trajectory(31, t0=5.0)
    stamps[30] = 6.5                               # after the backlog: a sample on the clock (a gap of 1.47 s)
    rules = InputRules(_core())                    # offline, the same rules: every sample, in order
    expected = None
    for k, (t, y) in enumerate(zip(stamps, angles)):
        if k in (0, 10, 30):
            set_clock({0: 5.0, 10: 6.0, 30: 6.5}[k])
        applied = torques[k - 1] if k else 0.0
        h.send(joint_state(stamp_of(t), ['motor_joint'], position=[y], effort=[applied]),
               expect_estimate=not 10 <= k < 30)
        expected, = rules.sample(stamp_of(t), y, applied=applied)
    assert len(h.estimates) == 11 and h.node.rules.used == 31
    assert [stamp_ns(m.header.stamp) for m in h.estimates] == [stamp_of(t) for t in stamps[:10] + stamps[30:]]
    v = expected.values                            # theta, omega, friction, their stds, alpha, alpha stds
    np.testing.assert_allclose(h.estimates[-1].position, [v[0], v[3]], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(h.friction[-1].position, v[6:12], rtol=1e-9, atol=1e-12)
    assert h.node.publish_gate.skipped == 20
    assert h.probe.spin_until(lambda: any((diagnostic_values(a, 'rukf_estimator') or {}).get(
        'estimates_not_published') == '20' for a in h.diagnostics))


def test_a_reset_while_behind_does_not_publish_old_estimates(harness_factory):
    # Behind by a second on the node clock, the filter resets (here a gap past max_gap; a flood did it with
    # outliers): the samples after the reset are as old as before and must stay unpublished (they used to go
    # out for as long as the node stayed behind).
    h = harness_factory(use_sim_time=True, max_gap=0.05)
    clock = h.probe.publisher(topics.CLOCK, Clock, qos=CLOCK_QOS)
    h.probe.wait_for_match(topics.CLOCK)
    stamps, angles, torques = _trajectory(30, t0=5.0)
    stamps[20:] = [5.2 + (k - 20) * DT for k in range(20, 30)]     # a gap of 0.18 s: a reset
    for k, (t, y) in enumerate(zip(stamps, angles)):
        if k in (0, 10):
            clock.publish(Clock(clock=ns_to_time(stamp_of({0: 5.0, 10: 6.0}[k]))))
            assert h.probe.spin_until(lambda k=k: h.node.get_clock().now().nanoseconds
                                        == stamp_of(5.0 if k == 0 else 6.0))
        h.send(joint_state(stamp_of(t), ['motor_joint'], position=[y], effort=[torques[k - 1] if k else 0.0]),
               expect_estimate=k < 10)
    assert h.node.rules.resets['gap'] == 1 and h.node.rules.used == 30
    assert len(h.estimates) == 10 and h.node.publish_gate.skipped == 20


def test_bad_input_is_dropped_counted_and_never_reaches_the_output(harness_factory):
    h = harness_factory()
    stamps, angles, torques = _trajectory(30, t0=1.0)
    core = _core()
    good = []

    def valid(k, torque_prev, command=None):
        h.send(encoder_msg(stamps[k], angles[k]), torque=command)
        good.append(core.step(stamps[k] - stamps[0], angles[k], torque_prev))

    valid(0, 0.0)
    t1 = stamps[1]
    bad_encoder = [
        (joint_state(stamp_of(t1), ['motor_joint'], position=[float('nan')]), 'non_finite'),
        (joint_state(stamp_of(t1), ['motor_joint'], position=[float('inf')]), 'non_finite'),
        (joint_state(stamp_of(t1), ['motor_joint'], position=[]), 'empty'),
        (joint_state(stamp_of(t1), [], position=[]), 'empty'),
        (joint_state(stamp_of(t1), ['motor_joint'], position=[0.1, 0.2]), 'mismatched_arrays'),
        (joint_state(stamp_of(t1), ['motor_joint', 'b'], position=[0.1, 0.2], velocity=[1.0]),
         'mismatched_arrays'),
        (joint_state(stamp_of(t1), ['wheel'], position=[0.1]), 'unknown_joint'),
        (joint_state(stamp_of(t1), ['motor_joint', 'motor_joint'], position=[0.1, 0.2]), 'duplicate_joint'),
        (joint_state(stamp_of(stamps[0]), ['motor_joint'], position=[0.0]), 'duplicate_stamp'),
        (joint_state(stamp_of(stamps[0] - 0.0005), ['motor_joint'], position=[0.0]),
         'out_of_order'),
        (joint_state(-1, ['motor_joint'], position=[0.0]), 'bad_stamp'),
    ]
    for msg, _ in bad_encoder:
        h.send(msg, expect_estimate=False)
    # Bad torque commands are dropped too; the estimator keeps the last good one (none: 0).
    for bad in (torque_msg(stamps[0], float('nan')), joint_state(stamp_of(stamps[0]), ['x'],
                                                                 effort=[1.0])):
        before = h.node.counters.received[topics.TORQUE_COMMAND]
        h.torque.publish(bad)
        assert h.probe.spin_until(lambda before=before: h.node.counters.received[topics.TORQUE_COMMAND] > before)
    valid(1, 0.0, torque_msg(stamps[0], 0.0))   # (with no torque at all its friction estimate is not published)
    for k in range(2, 30):
        h.send(encoder_msg(stamps[k], angles[k]), torque=torque_msg(stamps[k - 1], torques[k - 1]))
        good.append(core.step(stamps[k] - stamps[0], angles[k], torques[k - 1]))

    reasons = {}
    for _, reason in bad_encoder:
        reasons[ENCODER_DROP + reason] = reasons.get(ENCODER_DROP + reason, 0) + 1
    reasons[topics.TORQUE_COMMAND + ':non_finite'] = 1
    reasons[topics.TORQUE_COMMAND + ':unknown_joint'] = 1
    assert dict(h.node.counters.dropped) == reasons
    assert len(h.estimates) == 30 and all(finite_message(m) for m in h.estimates + h.friction)
    np.testing.assert_allclose([m.position[0] for m in h.estimates], [e.theta for e in good],
                               rtol=1e-9, atol=1e-12)
    assert h.node.resets == 0


def test_backward_time_jump_resets_once_confirmed_and_a_gap_is_bridged(harness_factory):
    h = harness_factory(time_jump_threshold=0.1)
    stamps, angles, torques = _trajectory(20, t0=10.0)
    for k in range(20):
        h.send(encoder_msg(stamps[k], angles[k]),
               torque=torque_msg(stamps[k - 1], torques[k - 1]) if k else None)
    # Simulation reset: time starts again at 0. The first sample back is held until the next one
    # confirms the new timeline; then the filter restarts once, re-initialised from the two samples.
    h.send(encoder_msg(0.0, 0.01), torque=torque_msg(stamps[-1], 0.3), expect_estimate=False)
    assert h.node.resets == 0 and h.node.rules.held == 1
    count = len(h.estimates)
    h.send(encoder_msg(0.001, 0.012))
    assert h.probe.spin_until(lambda: len(h.estimates) == count + 2 and len(h.friction) == count + 2)
    assert h.node.resets == 1 and h.node.rules.resets['time_jump'] == 1
    assert [stamp_ns(m.header.stamp) for m in h.estimates[-2:]] == [0, 1_000_000]
    # Independently: the line through the two samples gives theta at 0 and omega = 2 rad/s.
    config = FrictionEstimatorConfig()
    fresh = FrictionEstimator(config)
    std = np.array(config.initial_std)
    std[1] = max(std[1], 3.0)
    fresh.reset(x0=[0.01 - 2.0 * config.dt, 2.0, *config.initial_alpha], P0=np.diag(std ** 2))
    first = fresh.step(0.0, 0.01, 0.3)
    second = fresh.step(0.001, 0.012, 0.3)   # no command stamped 0: the latest one (counted)
    np.testing.assert_allclose([m.position[0] for m in h.estimates[-2:]], [first.theta, second.theta],
                               rtol=1e-9)
    np.testing.assert_allclose(h.estimates[-1].velocity[0], second.omega, rtol=1e-9)
    # A gap of 4 s: predicted across (no reset), same as the core over dt = 4 s.
    h.send(encoder_msg(4.001, 0.02), torque=torque_msg(0.001, 0.2))
    expected = fresh.step(4.001, 0.02, 0.2)
    assert h.node.resets == 1 and h.node.samples_missed == 3999
    np.testing.assert_allclose(h.estimates[-1].position[0], expected.theta, rtol=1e-9)
    np.testing.assert_allclose(h.estimates[-1].velocity[1], expected.omega_std, rtol=1e-9)
    assert all(finite_message(m) for m in h.estimates)


def test_gap_beyond_max_gap_resets_once_the_stream_goes_on(harness_factory):
    h = harness_factory(max_gap=2.0)
    h.send(encoder_msg(1.0, 0.0))
    h.send(encoder_msg(5.0, 0.0), expect_estimate=False)
    assert h.node.resets == 0
    h.send(encoder_msg(5.001, 0.0))
    assert h.probe.spin_until(lambda: len(h.estimates) == 3)
    assert h.node.rules.resets == {'gap': 1}


def test_max_gap_and_time_jump_threshold_are_bounded(ros_context):
    for name in ('max_gap', 'time_jump_threshold'):
        with pytest.raises(ParameterError, match=name):
            EstimatorNode(context=ros_context, parameter_overrides=overrides(**{name: 1e6}))


def test_burst_of_1000_messages(harness_factory):
    h = harness_factory()
    stamps, angles, _ = _trajectory(1000)
    for t, y in zip(stamps, angles):       # all at once, nothing spun in between
        h.encoder.publish(encoder_msg(t, y))
    # Wait until nothing more arrives (the reader keeps the newest `depth` of a burst it cannot take).
    last = -1
    while h.node.counters.received[topics.ENCODER] != last:
        last = h.node.counters.received[topics.ENCODER]
        h.probe.spin_for(0.3)
    received = h.node.counters.received[topics.ENCODER]
    assert 100 <= received <= 1000
    assert h.probe.spin_until(lambda: len(h.estimates) == received)
    assert h.node.counters.dropped_total() == 0
    assert all(finite_message(m) for m in h.estimates)
    # Which part of a burst survives is up to DDS (and the depth); what did arrive was all estimated,
    # in order, and the missing samples show up in the stamp-based count.
    index = [round(stamp_ns(m.header.stamp) * 1e-9 / DT) for m in h.estimates]
    assert index == sorted(index) and len(set(index)) == len(index)
    assert h.node.samples_missed == (index[-1] - index[0] + 1) - received


def test_diagnostics_report_rate_nis_drops_repairs_staleness(harness_factory):
    h = harness_factory(diagnostics_period=0.05)
    h.send(encoder_msg(0.0, 0.0))
    h.send(joint_state(stamp_of(0.001), ['motor_joint'], position=[float('nan')]),
           expect_estimate=False)

    def reported():
        return any(diagnostic_values(a, 'rukf_estimator') is not None
                   and diagnostic_values(a, 'rukf_estimator').get(
                       f'dropped {ENCODER_DROP}non_finite') == '1' for a in h.diagnostics)

    assert h.probe.spin_until(reported)
    values = next(diagnostic_values(a, 'rukf_estimator') for a in reversed(h.diagnostics))
    for key in ('rate_hz', 'nis', 'nis_mean', 'covariance_repairs', 'resets',
                'time_since_last_input', 'dropped_total', 'estimator', 'horizon'):
        assert key in values, key
    assert values['estimator'] == FrictionEstimatorConfig().estimator and values['horizon'] == '4'
    assert float(values['time_since_last_input']) >= 0.0
    assert math.isfinite(float(values['nis']))


def test_smoothed_window_ends_at_the_filtered_estimate(harness_factory):
    h = harness_factory(publish_window=True, horizon=4)
    stamps, angles, torques = _trajectory(10)
    for k in range(10):
        h.send(encoder_msg(stamps[k], angles[k]),
               torque=torque_msg(stamps[k - 1], torques[k - 1]) if k else None)
    assert h.probe.spin_until(lambda: len(h.window) == 10)
    last = h.window[-1]
    assert list(last.name) == ['motor_joint@-3', 'motor_joint@-2', 'motor_joint@-1',
                               'motor_joint@-0']
    assert stamp_ns(last.header.stamp) == stamp_ns(h.estimates[-1].header.stamp)
    np.testing.assert_allclose(last.position[-1], h.estimates[-1].position[0], rtol=1e-9)
    assert len(h.window[0].name) == 1      # the first windows are shorter


def test_runtime_noise_change_and_rejections(harness_factory, ros_context):
    h = harness_factory()
    stamps, angles, torques = _trajectory(20)

    def command(k):     # the torque before sample k (without one, its friction estimate is not published)
        return torque_msg(stamps[k - 1], torques[k - 1]) if k else None
    for k in range(10):
        h.send(encoder_msg(stamps[k], angles[k]), torque=command(k))
    theta_before = h.estimates[-1].position[0]
    ok, = h.node.set_parameters([Parameter('velocity_noise_density', value=0.05)])
    assert ok.successful and h.node.reconfigurations == 1
    assert h.node.estimator.config.velocity_noise_density == 0.05
    np.testing.assert_allclose(h.node.estimator.filter.mean[0], theta_before, rtol=1e-12)
    for k in range(10, 20):
        h.send(encoder_msg(stamps[k], angles[k]), torque=command(k))
    assert len(h.estimates) == 20 and all(finite_message(m) for m in h.estimates)
    bad, = h.node.set_parameters([Parameter('alpha_noise_density', value=[1e-4, -1.0, 0.0])])
    assert not bad.successful and 'alpha_noise_density' in bad.reason
    bad, = h.node.set_parameters([Parameter('horizon', value=8)])
    assert not bad.successful and 'horizon' in bad.reason
    with pytest.raises(ParameterError, match='horizon'):
        EstimatorNode(context=ros_context, parameter_overrides=overrides(horizon=0))
    with pytest.raises(ParameterError, match='estimator'):
        EstimatorNode(context=ros_context, parameter_overrides=overrides(estimator='kalman'))


def test_absurd_but_finite_values_never_leak_non_finite_output(harness_factory):
    h = harness_factory()
    h.send(encoder_msg(0.0, 0.0))
    h.send(encoder_msg(0.001, 1e300), torque=torque_msg(0.0, 1e300), expect_estimate=False)
    h.send(encoder_msg(0.002, 0.0), torque=torque_msg(0.001, 0.0))
    h.send(encoder_msg(0.003, 1e8), torque=torque_msg(0.002, 0.0), expect_estimate=False)   # gated
    h.send(encoder_msg(0.004, 0.0), torque=torque_msg(0.003, 0.0))
    assert all(finite_message(m) for m in h.estimates + h.friction)
    assert all(abs(m.position[0]) < 1.0 for m in h.estimates)
    # Refused up front (implausible), gated (an outlier): no reset needed, the filter goes on.
    assert dict(h.node.counters.dropped) == {ENCODER_DROP + 'implausible_value': 1, ENCODER_DROP + 'outlier': 1,
                                             topics.TORQUE_COMMAND + ':implausible_value': 1}
    assert h.node.resets == 0
