"""Pointing the estimator at a robot's /joint_states: one JointState with many joints at 1 kHz, the measured
effort reported by the drive. The estimator picks its joint by name, takes the applied torque from the effort
field (torque_source auto: present, so used; no torque topic at all), ignores the other joints — whatever they
hold — without counting them as bad input, and computes exactly what the core estimator computes from that
joint's angle and effort."""
import numpy as np
from node_driver import Published, joint_state_bytes
from rclpy.parameter import Parameter

from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.nodes.rukf_estimator import EstimatorNode

JOINTS = ['shoulder_pan', 'shoulder_lift', 'elbow', 'wrist_motor', 'wrist_1', 'wrist_2', 'gripper']
OURS = JOINTS.index('wrist_motor')
SAMPLES = 1500


def _robot_stream():
    """(stamp ns, serialized 7-joint JointState, angle, applied torque) at 1 kHz from the plant."""
    plant = MotorPlant(MotorParameters(), substep=1e-4)
    encoder = Encoder(4096)
    rng = np.random.default_rng(7)
    applied = 0.0
    for k in range(SAMPLES):
        stamp = 5_000_000_000 + k * 1_000_000
        angle = float(encoder.measure(plant.theta))
        position = rng.normal(0.0, 1.0, 7)
        velocity = rng.normal(0.0, 1.0, 7)
        effort = rng.normal(0.0, 5.0, 7)
        position[OURS], effort[OURS] = angle, applied
        position[0], velocity[5], effort[6] = np.nan, np.inf, 1e300     # other joints' troubles are theirs
        yield stamp, joint_state_bytes(stamp // 1_000_000_000, stamp % 1_000_000_000, JOINTS, position,
                                       velocity, effort), angle, applied
        applied = 0.8 * np.sin(2 * np.pi * k / 300.0)
        plant.advance(applied, 1e-3)


def test_seven_joint_stream_estimates_the_named_joint_from_its_effort(ros_context):
    node = EstimatorNode(context=ros_context, parameter_overrides=[
        Parameter('joint_name', value='wrist_motor'), Parameter('estimator', value='ukf')])
    try:
        estimates = Published(node.estimate_pub)
        core = FrictionEstimator(FrictionEstimatorConfig(estimator='ukf'))
        expected, first = [], None
        for stamp, data, angle, applied in _robot_stream():
            node._on_encoder(data)
            first = stamp if first is None else first
            expected.append(core.step((stamp - first) * 1e-9, angle, applied).theta)
        assert len(estimates) == SAMPLES
        assert node.counters.dropped_total() == 0, dict(node.counters.dropped)
        assert node.torque_unmatched == 0 and not node.pending
        assert estimates[0][1] == ('wrist_motor', 'wrist_motor_std')
        np.testing.assert_allclose([m[2][0] for m in estimates.messages], expected, rtol=1e-9, atol=1e-12)
    finally:
        node.destroy_node()


def test_torque_source_command_ignores_the_effort(ros_context):
    node = EstimatorNode(context=ros_context, parameter_overrides=[
        Parameter('joint_name', value='wrist_motor'), Parameter('estimator', value='ukf'),
        Parameter('torque_source', value='command'), Parameter('torque_wait', value=0.0)])
    try:
        estimates = Published(node.estimate_pub)
        core = FrictionEstimator(FrictionEstimatorConfig(estimator='ukf'))
        expected, first = [], None
        for n, (stamp, data, angle, _) in enumerate(_robot_stream()):
            if n == 200:
                break
            node._on_encoder(data)
            first = stamp if first is None else first
            expected.append(core.step((stamp - first) * 1e-9, angle, 0.0).theta)   # no command ever came
        np.testing.assert_allclose([m[2][0] for m in estimates.messages], expected, rtol=1e-9, atol=1e-12)
    finally:
        node.destroy_node()
