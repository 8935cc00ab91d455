"""controller in-process: the command equals the law written out by hand, stamps, saturation, the
watchdog (simulated time), bad input, runtime gains."""
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from node_driver import Published, Warnings, estimate_bytes, friction_bytes, set_clock
from rclpy.parameter import Parameter
from ros_helpers import Probe, diagnostic_values, finite_message, overrides, stamp_of
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from rukf_ros.control.law import delay_margin
from rukf_ros.nodes import topics
from rukf_ros.nodes.controller import ControllerNode
from rukf_ros.nodes.diagnostics import OK, WARN
from rukf_ros.nodes.joint_state import joint_state, ns_to_time, stamp_ns
from rukf_ros.nodes.parameters import ParameterError
from rukf_ros.nodes.qos import CLOCK_QOS

ALPHA = [0.3, 0.2, 0.02]
J, KP, KD, LIMIT, WS = 0.01, 144.0, 1.68, 5.0, 2.4   # the default parameters, written out


def reference(t, amplitude=2.8, fe=0.01, fc=1.0):
    """theta_r = A sin(a t) sin(b t) and its first two derivatives, by hand."""
    a, b = 2 * math.pi * fe, 2 * math.pi * fc
    theta = amplitude * math.sin(a * t) * math.sin(b * t)
    omega = amplitude * (a * math.cos(a * t) * math.sin(b * t) + b * math.sin(a * t) * math.cos(b * t))
    alpha = amplitude * (-(a * a + b * b) * math.sin(a * t) * math.sin(b * t)
                         + 2 * a * b * math.cos(a * t) * math.cos(b * t))
    return theta, omega, alpha


def expected_torque(t, theta, omega, alpha=ALPHA, kp=KP, kd=KD, compensation=True, limit=LIMIT):
    theta_r, omega_r, alpha_r = reference(t)
    u = J * alpha_r + kp * (theta_r - theta) + kd * (omega_r - omega)
    if compensation and omega != 0.0:
        a0, a1, a2 = alpha
        u += (a0 + a1 * math.exp(-(omega / WS) ** 2)) * math.copysign(1.0, omega) + a2 * omega
    return min(max(u, -limit), limit)


def estimate_msg(stamp: int, theta: float, omega: float, joint='motor_joint'):
    return joint_state(stamp, [joint, f'{joint}_std'], position=[theta, 1e-4],
                       velocity=[omega, 1e-2], effort=[0.0, 0.0])


def friction_msg(stamp: int, alpha=ALPHA):
    return joint_state(stamp, ['alpha0', 'alpha1', 'alpha2', 'alpha0_std', 'alpha1_std',
                               'alpha2_std'], position=[*alpha, 0.01, 0.01, 0.001])


class Harness:
    def __init__(self, context, **params):
        self.node = ControllerNode(context=context, parameter_overrides=overrides(**params))
        self.probe = Probe(context, self.node)
        self.estimate = self.probe.publisher(topics.STATE_ESTIMATE, JointState)
        self.friction = self.probe.publisher(topics.FRICTION_PARAMETERS, JointState)
        self.clock = self.probe.publisher(topics.CLOCK, Clock, qos=CLOCK_QOS)
        self.commands = self.probe.collect(topics.TORQUE_COMMAND, JointState)
        self.references = self.probe.collect(topics.REFERENCE, JointState)
        self.diagnostics = self.probe.collect(topics.DIAGNOSTICS, DiagnosticArray)
        self.probe.wait_for_match(topics.STATE_ESTIMATE)
        self.probe.wait_for_match(topics.FRICTION_PARAMETERS)
        assert self.probe.spin_until(lambda: self.node.command_pub.get_subscription_count() >= 1
                                     and self.node.reference_pub.get_subscription_count() >= 1)

    def now(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def set_clock(self, ns: int) -> None:
        self.probe.wait_for_match(topics.CLOCK)
        self.clock.publish(Clock(clock=ns_to_time(ns)))
        assert self.probe.spin_until(lambda: self.now() == ns)

    def send_alpha(self, msg) -> None:
        before = self.node.counters.received[topics.FRICTION_PARAMETERS]
        self.friction.publish(msg)
        assert self.probe.spin_until(
            lambda: self.node.counters.received[topics.FRICTION_PARAMETERS] > before)

    def send(self, msg, expect_command=True):
        before = self.node.counters.received[topics.STATE_ESTIMATE]
        count = len(self.commands)
        self.estimate.publish(msg)
        assert self.probe.spin_until(
            lambda: self.node.counters.received[topics.STATE_ESTIMATE] > before)
        if expect_command:
            assert self.probe.spin_until(lambda: len(self.commands) > count
                                         and len(self.references) > count)
            return self.commands[-1]
        self.probe.spin_for(0.02)
        assert len(self.commands) == count
        return None


@pytest.fixture
def make(ros_context):
    made = []

    def factory(**params):
        made.append(Harness(ros_context, **params))
        return made[-1]

    yield factory
    for h in made:
        h.probe.close()


# On the wall clock the watchdog would act while a slow test runs: timeouts far away there, and no
# estimate-age rule (these tests' stamps are not all on the node clock).
PATIENT = dict(stale_timeout=100.0, zero_torque_timeout=200.0, max_estimate_age=0.0)


def test_command_is_the_law_on_the_estimate_stamped_like_it(make):
    h = make(**PATIENT)
    t0 = h.now()                                   # wall-clock stamps: estimates are fresh
    h.send_alpha(friction_msg(t0))
    samples = [(0, 0.0, 0.0), (1, 0.001, 0.5), (2, 0.002, -0.7), (3, -0.01, 3.0)]
    for k, theta, omega in samples:
        stamp = t0 + k * 1_000_000
        h.send_alpha(friction_msg(stamp))
        command = h.send(estimate_msg(stamp, theta, omega))
        assert stamp_ns(command.header.stamp) == stamp and list(command.name) == ['motor_joint']
        np.testing.assert_allclose(command.effort[0], expected_torque(k * 1e-3, theta, omega),
                                   rtol=1e-12, atol=1e-12)
        ref = h.references[-1]
        assert stamp_ns(ref.header.stamp) == stamp
        np.testing.assert_allclose([ref.position[0], ref.velocity[0]], reference(k * 1e-3)[:2],
                                   rtol=1e-12, atol=1e-15)
        assert ref.effort[0] == command.effort[0]
    assert h.node.mode == 'normal' and h.node.alpha_unmatched == 0


def test_saturation_and_runtime_gains(make):
    h = make(**PATIENT)
    t0 = h.now()
    h.send_alpha(friction_msg(t0))
    command = h.send(estimate_msg(t0, 3.0, 0.0))           # far from the reference: saturates
    assert command.effort[0] == -LIMIT
    ok = h.node.set_parameters_atomically([Parameter('kp', value=50.0),
                                           Parameter('torque_limit', value=8.0)])
    assert ok.successful
    command = h.send(estimate_msg(t0 + 1_000_000, 0.05, 0.2))
    np.testing.assert_allclose(command.effort[0],
                               expected_torque(1e-3, 0.05, 0.2, kp=50.0, limit=8.0), rtol=1e-12)
    ok, = h.node.set_parameters([Parameter('compensation', value=False)])
    command = h.send(estimate_msg(t0 + 2_000_000, 0.05, 0.2))
    np.testing.assert_allclose(command.effort[0],
                               expected_torque(2e-3, 0.05, 0.2, kp=50.0, limit=8.0,
                                               compensation=False), rtol=1e-12)
    bad, = h.node.set_parameters([Parameter('zero_torque_timeout', value=50.0)])
    assert not bad.successful and 'zero_torque_timeout' in bad.reason
    bad, = h.node.set_parameters([Parameter('torque_limit', value=0.0)])
    assert not bad.successful and 'torque_limit' in bad.reason
    bad, = h.node.set_parameters([Parameter('compensation_velocity', value='guess')])
    assert not bad.successful and 'compensation_velocity' in bad.reason


def test_watchdog_drops_compensation_then_torque_on_simulated_time(make):
    h = make(use_sim_time=True, diagnostics_period=0.05, max_estimate_age=0.0)   # the stages alone
    base = stamp_of(10.0)
    h.set_clock(base)
    h.send_alpha(friction_msg(base))
    command = h.send(estimate_msg(base, 0.0, 1.0))
    np.testing.assert_allclose(command.effort[0], expected_torque(0.0, 0.0, 1.0), rtol=1e-12)

    count = len(h.commands)
    h.set_clock(base + stamp_of(0.03))                     # younger than stale_timeout: nothing
    h.probe.spin_for(0.05)
    assert len(h.commands) == count and h.node.mode == 'normal'

    h.set_clock(base + stamp_of(0.1))                      # stale: PD + feed-forward only
    assert h.probe.spin_until(lambda: len(h.commands) > count)
    command = h.commands[-1]
    assert stamp_ns(command.header.stamp) == base + stamp_of(0.1)
    np.testing.assert_allclose(command.effort[0],
                               expected_torque(0.1, 0.0, 1.0, compensation=False), rtol=1e-12)
    assert h.node.mode == 'no_compensation'

    h.set_clock(base + stamp_of(0.5))                      # past zero_torque_timeout
    assert h.probe.spin_until(lambda: h.commands[-1].effort[0] == 0.0
                              and stamp_ns(h.commands[-1].header.stamp) == base + stamp_of(0.5))
    assert h.node.mode == 'zero_torque'

    def reported(mode):
        return any((diagnostic_values(a, 'controller') or {}).get('mode') == mode
                   for a in h.diagnostics)

    assert h.probe.spin_until(lambda: reported('zero_torque'))
    # A fresh estimate brings feedback back at once, friction compensation only once the estimates
    # have stayed fresh for recovery_time (0.2 s): hysteresis.
    command = h.send(estimate_msg(base + stamp_of(0.5), 0.1, 0.8))
    np.testing.assert_allclose(command.effort[0], expected_torque(0.5, 0.1, 0.8, compensation=False),
                               rtol=1e-12)
    assert h.node.mode == 'no_compensation'
    for t in (0.54, 0.58, 0.62, 0.66):
        h.set_clock(base + stamp_of(t))
        h.send_alpha(friction_msg(base + stamp_of(t)))
        command = h.send(estimate_msg(base + stamp_of(t), 0.1, 0.8))
        np.testing.assert_allclose(command.effort[0],
                                   expected_torque(t, 0.1, 0.8, compensation=False), rtol=1e-12)
        assert h.node.mode == 'no_compensation'
    h.set_clock(base + stamp_of(0.7))
    h.send_alpha(friction_msg(base + stamp_of(0.7)))
    command = h.send(estimate_msg(base + stamp_of(0.7), 0.1, 0.8))
    np.testing.assert_allclose(command.effort[0], expected_torque(0.7, 0.1, 0.8), rtol=1e-12)
    assert h.node.mode == 'normal'
    assert h.node.mode_engaged == {'no_compensation': 2, 'zero_torque': 1}


def test_an_estimate_older_than_max_estimate_age_gets_zero_torque(make):
    # A backed-up graph delivers estimates at full rate, but a second old: the arrival watchdog sees
    # nothing wrong, the stamp does.
    h = make(use_sim_time=True, diagnostics_period=0.05)
    base = stamp_of(10.0)
    h.set_clock(base)
    h.send_alpha(friction_msg(base))
    command = h.send(estimate_msg(base, 0.0, 1.0))
    np.testing.assert_allclose(command.effort[0], expected_torque(0.0, 0.0, 1.0), rtol=1e-12)
    h.set_clock(base + stamp_of(1.0))
    for k in range(1, 4):                                  # 1 s old, 1 ms apart
        stamp = base + k * 1_000_000
        h.send_alpha(friction_msg(stamp))
        h.send(estimate_msg(stamp, 0.0, 1.0))
        assert h.probe.spin_until(lambda stamp=stamp: any(stamp_ns(m.header.stamp) == stamp
                                                              for m in h.commands))
        answer, = [m for m in h.commands if stamp_ns(m.header.stamp) == stamp]
        assert answer.effort[0] == 0.0
    assert h.node.mode == 'zero_torque' and h.node.supervisor.stale_estimates == 3
    assert h.node.mode_engaged['zero_torque'] == 1

    def reported():
        return any((diagnostic_values(a, 'controller') or {}).get('stale_estimates') == '3'
                   for a in h.diagnostics)

    assert h.probe.spin_until(reported)
    # A fresh one (within max_estimate_age of the clock): feedback again, compensation after recovery_time.
    fresh = base + stamp_of(1.0) - stamp_of(0.002)
    h.send(estimate_msg(fresh, 0.1, 0.8))
    assert h.probe.spin_until(lambda: any(stamp_ns(m.header.stamp) == fresh for m in h.commands))
    command, = [m for m in h.commands if stamp_ns(m.header.stamp) == fresh]
    np.testing.assert_allclose(command.effort[0],
                               expected_torque(0.998, 0.1, 0.8, compensation=False), rtol=1e-12)
    assert h.node.mode == 'no_compensation'
    # Off: the same old estimate is answered with the law.
    ok, = h.node.set_parameters([Parameter('max_estimate_age', value=0.0)])
    assert ok.successful
    h.set_clock(base + stamp_of(2.0))
    h.send(estimate_msg(fresh + 1_000_000, 0.1, 0.8))
    assert h.probe.spin_until(lambda: any(stamp_ns(m.header.stamp) == fresh + 1_000_000 for m in h.commands))
    command, = [m for m in h.commands if stamp_ns(m.header.stamp) == fresh + 1_000_000]
    assert command.effort[0] != 0.0 and h.node.supervisor.stale_estimates == 3


def test_watchdog_commands_no_pd_on_an_estimate_older_than_max_estimate_age(make):
    h = make(use_sim_time=True)                            # stale_timeout 0.05 s, max_estimate_age 0.05 s
    base = stamp_of(10.0)
    h.set_clock(base)
    h.send_alpha(friction_msg(base))
    h.send(estimate_msg(base, 0.0, 1.0))
    h.set_clock(base + stamp_of(0.1))                      # stage no_compensation, the estimate 0.1 s old
    assert h.probe.spin_until(lambda: stamp_ns(h.commands[-1].header.stamp) == base + stamp_of(0.1))
    assert h.commands[-1].effort[0] == 0.0 and h.node.mode == 'no_compensation'


def test_bad_input_is_dropped_and_counted(make):
    h = make(**PATIENT)
    t0 = h.now()
    h.send_alpha(friction_msg(t0))
    h.send(estimate_msg(t0, 0.0, 0.0))
    bad = [
        (estimate_msg(t0 + 1_000_000, float('nan'), 0.0), 'non_finite'),
        (estimate_msg(t0 + 1_000_000, 0.0, float('-inf')), 'non_finite'),
        (joint_state(t0 + 1_000_000, ['motor_joint'], position=[], velocity=[]), 'empty'),
        (joint_state(t0 + 1_000_000, ['motor_joint'], position=[0.0, 1.0], velocity=[0.0]),
         'mismatched_arrays'),
        (estimate_msg(t0 + 1_000_000, 0.0, 0.0, joint='wheel'), 'unknown_joint'),
        (estimate_msg(t0, 0.0, 0.0), 'duplicate_stamp'),
        (estimate_msg(t0 - 1_000_000, 0.0, 0.0), 'out_of_order'),
    ]
    for msg, _ in bad:
        h.send(msg, expect_command=False)
    h.send_alpha(friction_msg(t0, alpha=[float('nan'), 0.2, 0.02]))
    h.send_alpha(joint_state(t0, ['alpha0'], position=[0.3]))
    np.testing.assert_array_equal(h.node.alpha_hat, ALPHA)      # unchanged by the bad ones
    command = h.send(estimate_msg(t0 + 1_000_000, 0.0, 0.5))
    np.testing.assert_allclose(command.effort[0], expected_torque(1e-3, 0.0, 0.5), rtol=1e-12)
    expected = {}
    for _, reason in bad:
        key = f'{topics.STATE_ESTIMATE}:{reason}'
        expected[key] = expected.get(key, 0) + 1
    expected[f'{topics.FRICTION_PARAMETERS}:non_finite'] = 1
    expected[f'{topics.FRICTION_PARAMETERS}:unknown_joint'] = 1
    assert dict(h.node.counters.dropped) == expected
    assert all(finite_message(m) for m in h.commands + h.references)


def test_backward_jump_restarts_the_reference(make):
    h = make(**PATIENT)
    t0 = h.now()
    h.send(estimate_msg(t0, 0.0, 0.0))
    h.send(estimate_msg(t0 + stamp_of(0.05), 0.0, 0.0))
    back = t0 - stamp_of(1000.0)                                      # a bag restarted
    h.send(estimate_msg(back, 0.0, 0.0), expect_command=False)        # one stray stamp: dropped
    h.send(estimate_msg(back + 1_000_000, 0.0, 0.0), expect_command=False)
    assert h.node.restarts == 0
    command = h.send(estimate_msg(back + 2_000_000, 0.0, 0.0))        # the third continues it
    assert h.node.restarts == 1
    assert h.node.counters.dropped[f'{topics.STATE_ESTIMATE}:stamp_jump'] == 2
    # t = 0 again at the new origin; the estimate has just arrived, so: the full law (alpha = 0).
    assert h.references[-1].position[0] == 0.0
    np.testing.assert_allclose(command.effort[0], expected_torque(0.0, 0.0, 0.0, alpha=(0, 0, 0)),
                               rtol=1e-12)


def test_invalid_start_up_parameters(ros_context):
    with pytest.raises(ParameterError, match='zero_torque_timeout'):
        ControllerNode(context=ros_context,
                       parameter_overrides=overrides(stale_timeout=0.5, zero_torque_timeout=0.1))
    with pytest.raises(ParameterError, match='kd'):
        ControllerNode(context=ros_context, parameter_overrides=overrides(kd=-1.0))


def test_burst_and_gap(make):
    h = make(use_sim_time=True)
    base = stamp_of(20.0)
    h.set_clock(base)
    h.send_alpha(friction_msg(base))
    for k in range(1000):                                 # a burst, nothing spun in between
        h.estimate.publish(estimate_msg(base + k * 1_000_000, 0.0, 0.1))
    last = -1
    while h.node.counters.received[topics.STATE_ESTIMATE] != last:
        last = h.node.counters.received[topics.STATE_ESTIMATE]
        h.probe.spin_for(0.3)
    received = h.node.counters.received[topics.STATE_ESTIMATE]
    assert received >= 100
    assert h.probe.spin_until(lambda: len(h.commands) == received)
    assert all(finite_message(m) for m in h.commands) and h.node.counters.dropped_total() == 0
    stamps = [stamp_ns(m.header.stamp) for m in h.commands]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)

    # A gap of 5 s of simulated time: the watchdog takes the torque to zero meanwhile...
    h.set_clock(base + stamp_of(5.0))
    assert h.probe.spin_until(lambda: h.node.mode == 'zero_torque' and h.commands[-1].effort[0] == 0.0)
    # ...and the next estimate gets feedback again (compensation after recovery_time), with the
    # reference 5 s on.
    command = h.send(estimate_msg(base + stamp_of(5.0), 0.2, 0.3))
    np.testing.assert_allclose(command.effort[0], expected_torque(5.0, 0.2, 0.3, compensation=False),
                               rtol=1e-12)
    assert h.node.mode == 'no_compensation'


def test_estimate_waits_for_the_friction_estimate_of_its_stamp(make):
    h = make(**PATIENT)
    t0 = h.now()
    h.send_alpha(friction_msg(t0))
    h.send(estimate_msg(t0, 0.0, 0.5))
    # Estimate k arrives before its friction estimate: the command waits and uses the new alpha.
    new_alpha = [0.5, 0.1, 0.03]
    count = len(h.commands)
    h.estimate.publish(estimate_msg(t0 + 1_000_000, 0.0, 0.5))
    assert h.probe.spin_until(lambda: h.node.pending is not None)
    assert len(h.commands) == count
    h.friction.publish(friction_msg(t0 + 1_000_000, alpha=new_alpha))
    assert h.probe.spin_until(lambda: len(h.commands) > count)
    np.testing.assert_allclose(h.commands[-1].effort[0],
                               expected_torque(1e-3, 0.0, 0.5, alpha=new_alpha), rtol=1e-12)
    assert h.node.alpha_unmatched == 0
    # No friction estimate at all for the next one: served after alpha_wait with the latest alpha.
    command = h.send(estimate_msg(t0 + 2_000_000, 0.0, 0.5))
    np.testing.assert_allclose(command.effort[0], expected_torque(2e-3, 0.0, 0.5, alpha=new_alpha),
                               rtol=1e-12)
    assert h.node.alpha_unmatched == 1 and not h.node.wait_for_alpha


# -- callbacks driven directly (test/node_driver.py): the defects found by adversarial publishers --

@pytest.fixture
def direct(ros_context):
    """A controller on simulated time whose callbacks the test calls itself."""
    made = []

    def factory(**params):
        node = ControllerNode(context=ros_context,
                              parameter_overrides=overrides(use_sim_time=True, **params))
        made.append(node)
        node.commands = Published(node.command_pub)
        node.warnings = Warnings(node)
        return node

    yield factory
    for node in made:
        node.destroy_node()


def _stream(node, start_ns, count, period_ns=1_000_000, theta=0.0, omega=0.5, friction=True):
    """``count`` estimates (with their friction estimates), the clock following the stamps."""
    for k in range(count):
        stamp = start_ns + k * period_ns
        set_clock(node, stamp)
        if friction:
            node._on_friction(friction_bytes(stamp))
        node._on_estimate(estimate_bytes(stamp, theta, omega))
    return start_ns + (count - 1) * period_ns


def test_a_far_off_stamp_while_an_estimate_waits_does_not_crash(direct):
    node = direct()
    base = stamp_of(10.0)
    last = _stream(node, base, 5)
    node._on_estimate(estimate_bytes(last + 1_000_000, 0.0, 0.5))     # waits for its friction estimate
    assert node.pending is not None
    for far in (stamp_of(1.0), stamp_of(2_000_000_000.0), last + 2_000_000, stamp_of(3.0)):
        node._on_estimate(estimate_bytes(far, 0.0, 0.5))              # used to raise TypeError
    # Two estimators at once (one on other stamps): interleaved, neither crashes the controller.
    count = len(node.commands)
    mine = [last + (10 + k) * 1_000_000 for k in range(50)]
    for k, stamp in enumerate(mine):
        set_clock(node, stamp)
        node._on_estimate(estimate_bytes(stamp, 0.0, 0.5))
        node._on_estimate(estimate_bytes(stamp_of(500.0) + k * 1_000_000, 0.0, 0.5))
    node._on_alpha_timer()
    assert all(math.isfinite(m[4][0]) and abs(m[4][0]) <= LIMIT for m in node.commands)
    # The established estimator's stamps are commanded; the other one's are dropped as jumps.
    assert [m[0] for m in node.commands[count:]] == mine[:len(node.commands) - count]
    assert len(node.commands) - count >= 49 and node.restarts == 0
    assert node.counters.dropped[f'{topics.STATE_ESTIMATE}:stamp_jump'] >= 50


def test_a_stamp_in_2038_does_not_disable_the_watchdog(direct):
    node = direct()
    base = stamp_of(10.0)
    last = _stream(node, base, 20)
    count = len(node.commands)
    node._on_estimate(estimate_bytes(stamp_of(2_147_000_000.0), 0.0, 0.5))   # 2038, then silence
    assert len(node.commands) == count            # not used: nothing commanded on it
    for k in range(1, 300):                       # 3 s of silence on the node clock
        set_clock(node, last + k * 10_000_000)
        node._on_watchdog()
    assert node.mode == 'zero_torque'
    assert node.commands[-1][4] == (0.0,) and node.commands[-1][0] == last + 299 * 10_000_000
    assert node._report()[2]['estimate_age'] > 2.9


@pytest.mark.parametrize('stray', [0.0, 2_147_000_000.0], ids=['stamp 0', '2038'])
def test_a_stray_first_estimate_does_not_shift_the_reference(direct, stray):
    node = direct()
    references = Published(node.reference_pub)
    base = stamp_of(10.0)
    set_clock(node, base)
    node._on_friction(friction_bytes(stamp_of(stray)))
    node._on_estimate(estimate_bytes(stamp_of(stray), 0.0, 0.0))      # a stray first (ros2 topic pub's 0)
    count = len(node.commands)
    _stream(node, base + 1_000_000, 3, omega=0.0)                     # the real estimates, on the clock
    assert [m[0] for m in node.commands[count:]] == [base + k * 1_000_000 for k in (1, 2, 3)]
    _, _, theta_r, omega_r, effort = references[count]
    assert theta_r == (0.0,) and omega_r == (0.0,)                    # the reference starts at 0
    assert abs(effort[0] - J * reference(0.0)[2]) < 1e-9             # feed-forward only: not saturated
    assert node.restarts == 1


def test_absurd_friction_estimates_are_refused(direct):
    node = direct()
    base = stamp_of(10.0)
    last = _stream(node, base, 3)
    for alpha in ((1e308, 0.2, 0.02), (-1e308, 0.2, 0.02), (0.3, 50.0, 0.02), (0.3, 0.2, -5.0)):
        node._on_friction(friction_bytes(last, alpha))
        np.testing.assert_array_equal(node.alpha_hat, ALPHA)
    assert node.counters.dropped[f'{topics.FRICTION_PARAMETERS}:implausible'] == 4
    level, message, _ = node._report()
    assert level == WARN and 'implausible' in message
    node._on_friction(friction_bytes(last))
    assert node._report()[:2] == (OK, 'tracking')
    count = len(node.commands)
    for theta, omega in ((1e10, 0.0), (0.0, -1e308), (1.0001e4, 0.0), (0.0, 1000.5)):
        node._on_estimate(estimate_bytes(last + 1_000_000, theta, omega))
    assert len(node.commands) == count and node.pending is None
    assert node.counters.dropped[f'{topics.STATE_ESTIMATE}:implausible'] == 4
    # The ranges are parameters (runtime): a wider alpha_max admits what was refused.
    ok, = node.set_parameters([Parameter('alpha_max', value=[10.0, 60.0, 1.0])])
    assert ok.successful
    node._on_friction(friction_bytes(last, (0.3, 50.0, 0.02)))
    np.testing.assert_array_equal(node.alpha_hat, [0.3, 50.0, 0.02])
    bad, = node.set_parameters([Parameter('alpha_min', value=[0.0, 70.0, 0.0])])
    assert not bad.successful and 'alpha_min' in bad.reason
    bad, = node.set_parameters([Parameter('jump_confirmations', value=0)])
    assert not bad.successful and 'jump_confirmations' in bad.reason


def test_runtime_watchdog_and_timeline_parameters(direct):
    node = direct()
    ok = node.set_parameters_atomically([Parameter('recovery_time', value=0.0),
                                         Parameter('jump_confirmations', value=1),
                                         Parameter('watchdog_log_period', value=0.0)])
    assert ok.successful
    base = stamp_of(10.0)
    last = _stream(node, base, 3)
    set_clock(node, last + stamp_of(0.1))
    node._on_watchdog()
    assert node.mode == 'no_compensation'
    _stream(node, last + stamp_of(0.1), 1)            # no hysteresis: straight back
    assert node.mode == 'normal'
    _stream(node, stamp_of(1.0), 1)                   # adopted at once
    assert node.restarts == 1
    assert node.warnings.lines == ['watchdog: normal -> no_compensation',
                                   'watchdog: no_compensation -> normal',
                                   'estimate stamps jumped: reference restarted']


def test_a_flapping_watchdog_logs_a_few_lines_and_does_not_flap(direct):
    node = direct()
    base = stamp_of(10.0)
    stamp = _stream(node, base, 3)
    for _ in range(500):      # estimates 60 ms apart: each gap is past stale_timeout (50 ms)
        stamp += 60_000_000
        set_clock(node, stamp - 1)
        node._on_watchdog()
        set_clock(node, stamp)
        node._on_friction(friction_bytes(stamp))
        node._on_estimate(estimate_bytes(stamp, 0.0, 0.5))
    assert len(node.warnings.lines) <= 2, node.warnings.lines[:5]
    # Hysteresis: compensation comes back only after estimates have stayed fresh for a while.
    assert node.mode == 'no_compensation' and node.mode_engaged['no_compensation'] == 1
    level, message, values = node._report()
    assert level == WARN and message.startswith('estimates fresh again')
    assert values['estimate_age'] == 0.0 and values['watchdog_log_held_back'] == 0


def test_an_age_limit_past_the_delay_margin_is_warned_about(direct):
    node = direct()
    assert 'delay margin 6.14 ms' in node.startup_summary()
    assert not node.warnings.lines                      # the default 3 ms is inside the 6.1 ms margin
    for age in (0.01, 0.0):
        ok, = node.set_parameters([Parameter('max_estimate_age', value=age)])
        assert ok.successful
    assert len(node.warnings.lines) == 2
    assert all('delay margin' in line and '6.14 ms' in line for line in node.warnings.lines)
    assert 'max_estimate_age 10 ms' in node.warnings.lines[0] and 'max_estimate_age off' in node.warnings.lines[1]
    # Softer gains have a larger margin: 10 ms is inside it, no new warning.
    ok = node.set_parameters_atomically([Parameter('kp', value=4.0), Parameter('kd', value=0.28),
                                         Parameter('max_estimate_age', value=0.01)])
    assert ok.successful and delay_margin(4.0, 0.28, 0.01) > 0.01
    assert len(node.warnings.lines) == 2
