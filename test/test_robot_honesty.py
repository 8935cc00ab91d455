"""Honest estimates on a robot's stream (issue 22 item 3, issue 23 items 4 and 5):

* no torque at all (a position-only stream, torque_source auto, no command): angle and velocity are published,
  friction parameters are not, and the diagnostics WARN names the cause (not the NIS band);
* a stream refused as a whole gets one throttled WARN, and an ERROR on /diagnostics, naming the topic as
  remapped, the joint, the field and the parameter to change;
* torque_source auto with the joint's effort NaN (ros2_control's missing interface) means "no effort
  reported": the command topic is used, nothing is dropped;
* a continuous joint wrapping at +-pi (continuous_joint) is unwrapped and never re-initialised across a wrap.
"""
import math

import numpy as np
import pytest
from node_driver import Warnings, joint_state_bytes
from ros_helpers import overrides

from rukf_ros.cdr import JointStateWriter
from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.input_rules import InputRules, InputRuleSettings
from rukf_ros.nodes import diagnostics
from rukf_ros.nodes.rukf_estimator import EstimatorNode

JOINTS = ['shoulder', 'elbow', 'wrist_motor']
COMMAND = JointStateWriter(['wrist_motor'], (0, 0, 1))
REMAP = ['--ros-args', '-r', '/motor/encoder:=/joint_states']


def command_bytes(stamp, torque):
    return COMMAND.encode(stamp, torque)


@pytest.fixture
def estimator_factory(ros_context):
    """``make(cli_args=REMAP, **params)``: an estimator of the robot's joint ``wrist_motor`` on /joint_states
    (UKF, no torque wait; ``params`` override), destroyed after the test."""
    made = []

    def make(cli_args=REMAP, **params):
        values = dict(joint_name='wrist_motor', estimator='ukf', torque_wait=0.0)
        values.update(params)
        made.append(EstimatorNode(context=ros_context, parameter_overrides=overrides(**values), cli_args=cli_args))
        return made[-1]

    yield make
    for node in made:
        node.destroy_node()


def _recorded(node):
    published = {'state': [], 'friction': []}
    node.estimate_pub.publish = lambda data: published['state'].append(data)
    node.friction_pub.publish = lambda data: published['friction'].append(data)
    return published


def _message(k, angle, effort=None, period_ns=4_000_000):
    stamp = 1_000_000_000 + k * period_ns
    efforts = () if effort is None else (0.0, 0.0, effort)
    return stamp, joint_state_bytes(stamp // 1_000_000_000, stamp % 1_000_000_000, JOINTS,
                                    (0.1, 0.2, angle), (), efforts)


def test_no_torque_publishes_the_state_not_the_friction_and_says_why(estimator_factory):
    node = estimator_factory()
    published, log = _recorded(node), Warnings(node)
    for k in range(300):
        node._on_encoder(_message(k, 0.002 * k)[1])
    # the first estimate (no interval before it: the configured prior) is the only friction message
    assert len(published['state']) == node.estimates > 250 and len(published['friction']) == 1
    level, message, values = node._report()
    assert level == diagnostics.WARN, message
    assert 'no torque' in message and "'wrist_motor'" in message and 'friction parameters not' in message
    assert '/joint_states' in message and values['torque_unknown'] == node.estimates - 1
    assert log.lines and 'no torque' in log.lines[0]


def test_a_command_makes_the_torque_known_again(estimator_factory):
    node = estimator_factory()
    published = _recorded(node)
    for k in range(50):
        stamp, data = _message(k, 0.01 * k)
        node._on_torque(command_bytes(stamp, 0.2))
        node._on_encoder(data)
    assert len(published['friction']) == len(published['state']) == 50
    assert node._report()[0] == diagnostics.OK


def test_a_stream_refused_as_a_whole_names_topic_joint_field_and_parameter(estimator_factory):
    node = estimator_factory(torque_source='effort')
    published, log = _recorded(node), Warnings(node)
    for k in range(100):
        node._on_encoder(_message(k, 0.0)[1])          # no effort at all
    assert published['state'] == []
    level, message, values = node._report()
    assert level == diagnostics.ERROR
    for part in ('/joint_states', "'wrist_motor'", 'no effort', 'torque_source'):
        assert part in message, (part, message)
    assert log.lines and log.lines[0] == message.replace('100 in a row', '20 in a row')
    assert values['dropped /joint_states:empty'] == 100


def test_an_unknown_joint_is_named_with_what_the_stream_has(estimator_factory):
    node = estimator_factory(joint_name='wrist')
    for k in range(30):
        node._on_encoder(_message(k, 0.0, effort=0.1)[1])
    level, message, _ = node._report()
    assert level == diagnostics.ERROR and "'wrist'" in message and 'wrist_motor' in message
    assert 'joint_name' in message


def test_auto_takes_nan_effort_as_not_reported_and_uses_the_command(estimator_factory):
    node = estimator_factory(torque_source='auto')
    published = _recorded(node)
    for k in range(200):
        stamp, data = _message(k, 0.001 * k, effort=math.nan)
        node._on_torque(command_bytes(stamp, 0.1))
        node._on_encoder(data)
    assert len(published['state']) == len(published['friction']) == 200
    assert node.counters.dropped_total() == 0, dict(node.counters.dropped)
    assert node.torque_unmatched == 0 and node.effort_not_reported == 200


def test_effort_source_still_refuses_nan_effort(estimator_factory):
    node = estimator_factory(torque_source='effort')
    for k in range(30):
        node._on_encoder(_message(k, 0.0, effort=math.nan)[1])
    assert node.counters.dropped['/joint_states:non_finite'] == 30
    assert 'effort nan' in node._report()[1]


def _spinning_joint(seconds=3.0, rate=1000.0, torque=0.64):
    """A joint driven up to ~17 rad/s; positions wrapped to [-pi, pi) as a continuous joint reports them."""
    plant, encoder = MotorPlant(MotorParameters(), substep=1e-4), Encoder(4096)
    plant.reset(theta=0.0, omega=16.0)
    out = []
    for k in range(int(seconds * rate)):
        angle = float(encoder.measure(plant.theta))
        out.append((int(1e9 + k * 1e9 / rate), (angle + math.pi) % (2 * math.pi) - math.pi, plant.theta,
                    plant.omega))
        plant.advance(torque, 1.0 / rate)
    return out


def _run_rules(samples, continuous):
    rules = InputRules(FrictionEstimator(FrictionEstimatorConfig(estimator='ukf')),
                       InputRuleSettings(continuous=continuous))
    estimates = []
    for stamp, wrapped, theta, omega in samples:
        for e in rules.sample(stamp, wrapped, applied=0.64):
            estimates.append((e.values[0], e.values[1], theta, omega))
    return rules, np.array(estimates)


def test_continuous_joint_is_unwrapped_and_never_reset_across_a_wrap():
    samples = _spinning_joint()
    wraps = sum(abs(b[1] - a[1]) > math.pi for a, b in zip(samples, samples[1:]))
    assert wraps >= 6
    rules, est = _run_rules(samples, continuous=True)
    # (the configured prior says "at rest": the start check re-initialises from the data once, before any wrap)
    assert 'lost' not in rules.resets and sum(rules.resets.values()) <= 1 and not rules.dropped
    assert len(est) == len(samples)
    settled = est[200:]
    assert np.max(np.abs(settled[:, 1] - settled[:, 3])) < 1.0          # velocity: no -735 rad/s after a wrap
    unwrapped_offset = settled[:, 0] - settled[:, 2]                     # angle counts whole turns from the first
    assert np.ptp(unwrapped_offset) < 0.05


def test_without_continuous_joint_the_wraps_are_counted_for_the_hint():
    rules, _ = _run_rules(_spinning_joint(seconds=1.0), continuous=False)
    assert rules.wrap_suspects >= 2
