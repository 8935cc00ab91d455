"""omega_s on a robot (issue 22 item 5): with estimate_omega_s the Stribeck velocity and its std are published
on /rukf/friction_parameters (names omega_s, omega_s_std) and on /diagnostics; on a joint already moving at
start (the issue's case: 6.3 rad/s, Coulomb 0.3 + viscous 0.02, no Stribeck hump, the robot config's first
guess omega_s 1.0) the estimation of omega_s is refused with a WARN saying why, and the friction parameters are
estimated with omega_s fixed -- not confidently wrong (before: omega_s pinned at 0.001, alpha1 -2.6 +- 0.2)."""
import math

import numpy as np
import yaml
from node_driver import Warnings, joint_state_bytes
from ros_helpers import CONFIG, overrides

from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.nodes import diagnostics
from rukf_ros.nodes.joint_state import decode_joint_state
from rukf_ros.nodes.rukf_estimator import ALPHA_NAMES, OMEGA_S_NAMES, EstimatorNode

RATE = 200.0
TRUTH = (0.3, 0.0, 0.02)


def _robot_node(context):
    values = yaml.safe_load((CONFIG / 'rukf_estimator_robot.yaml').read_text())['rukf_estimator']['ros__parameters']
    values.pop('use_sim_time')
    values['torque_wait'] = 0.0
    return EstimatorNode(context=context, parameter_overrides=overrides(**values))


def _drive(node, seconds, omega0):
    plant = MotorPlant(MotorParameters(alpha=TRUTH, omega_s=2.4), substep=1e-4)
    plant.reset(theta=0.0, omega=omega0)
    encoder, applied, friction = Encoder(4096), 0.0, []
    node.friction_pub.publish = lambda data: friction.append(decode_joint_state(bytes(data)))
    for k in range(int(seconds * RATE)):
        stamp = 1_000_000_000 + int(k * 1e9 / RATE)
        node._on_encoder(joint_state_bytes(stamp // 1_000_000_000, stamp % 1_000_000_000, ['wrist_motor'],
                                           [float(encoder.measure(plant.theta))], [], [applied]))
        applied = 0.426 + 0.15 * math.sin(2 * math.pi * 0.3 * k / RATE)
        plant.advance(applied, 1.0 / RATE)
    return friction


def test_moving_at_start_refuses_omega_s_with_a_reason_and_stays_honest(ros_context):
    node = _robot_node(ros_context)
    try:
        log = Warnings(node)
        friction = _drive(node, 20.0, omega0=6.3)
        assert any('estimate_omega_s refused' in line and '6.' in line for line in log.lines), log.lines
        level, message, values = node._report()
        assert level == diagnostics.WARN and 'estimate_omega_s refused' in message
        assert values['omega_s_estimated'] is False and values['omega_s'] == 1.0
        names, position = friction[-1][2], friction[-1][3]
        assert names == ALPHA_NAMES + OMEGA_S_NAMES
        alpha, alpha_std = np.array(position[:3]), np.array(position[3:6])
        assert position[6:] == (1.0, 0.0)                       # fixed at the first guess, std 0
        assert abs(alpha[0] - TRUTH[0]) < 0.03 and abs(alpha[2] - TRUTH[2]) < 0.003, alpha
        assert abs(alpha[1] - TRUTH[1]) <= 3 * alpha_std[1] + 0.02, (alpha, alpha_std)
    finally:
        node.destroy_node()


def test_at_rest_omega_s_is_estimated_and_published_with_its_std(ros_context):
    node = _robot_node(ros_context)
    try:
        friction = _drive(node, 1.0, omega0=0.0)
        assert not node.omega_s_refused
        names, position = friction[-1][2], friction[-1][3]
        assert names == ALPHA_NAMES + OMEGA_S_NAMES
        omega_s, omega_s_std = position[6:]
        assert (omega_s, omega_s_std) == node.estimator.omega_s_estimate() and omega_s_std > 0
        assert node._report()[2]['omega_s_estimated'] is True
    finally:
        node.destroy_node()
