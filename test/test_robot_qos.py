"""Robot streams' QoS: a sensor driver often publishes /joint_states BEST_EFFORT. The estimator's input QoS is a
parameter (``input_qos``: ``reliable`` for the lock-step graph, ``best_effort`` -- which matches RELIABLE and
BEST_EFFORT publishers alike -- for a robot), and ``qos_overrides`` is honoured the rclpy way
(QoSOverridingOptions: ``qos_overrides.<resolved topic>.subscription.reliability``), on the topic as remapped."""
import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import Probe, encoder_msg, overrides
from sensor_msgs.msg import JointState

from rukf_ros.nodes import topics
from rukf_ros.nodes.parameters import ParameterError
from rukf_ros.nodes.rukf_estimator import EstimatorNode

BEST_EFFORT = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                         history=HistoryPolicy.KEEP_LAST, depth=10)
RELIABLE = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=10)


def _receives(context, publisher_qos, topic=topics.ENCODER, cli_args=None, **params):
    """How many of 20 encoder messages published with ``publisher_qos`` the estimator took."""
    node = EstimatorNode(context=context, parameter_overrides=overrides(torque_source='effort', **params),
                         cli_args=cli_args)
    probe = Probe(context, node)
    try:
        publisher = probe.node.create_publisher(JointState, topic, publisher_qos)
        matched = probe.spin_until(lambda: publisher.get_subscription_count() >= 1, timeout=5.0)
        if not matched:
            return 0, node.encoder_sub.qos_profile
        for k in range(20):
            msg = encoder_msg(k * 1e-3, 0.0)
            msg.effort = [0.0]
            publisher.publish(msg)
        probe.spin_until(lambda: node.counters.received[node.encoder_topic] >= 20, timeout=30.0)
        return node.counters.received[node.encoder_topic], node.encoder_sub.qos_profile
    finally:
        probe.close()


def test_best_effort_input_takes_best_effort_and_reliable_publishers(ros_context):
    for publisher_qos in (BEST_EFFORT, RELIABLE):
        received, profile = _receives(ros_context, publisher_qos, input_qos='best_effort')
        assert received == 20, publisher_qos.reliability
        assert profile.reliability == ReliabilityPolicy.BEST_EFFORT


def test_reliable_default_keeps_the_lock_step_profile(ros_context):
    received, profile = _receives(ros_context, RELIABLE)
    assert received == 20 and profile.reliability == ReliabilityPolicy.RELIABLE


def test_qos_overrides_apply_to_the_remapped_topic(ros_context):
    name = 'qos_overrides./joint_states.subscription.reliability'
    received, profile = _receives(ros_context, BEST_EFFORT, topic='/joint_states',
                                  cli_args=['--ros-args', '-r', '/motor/encoder:=/joint_states',
                                            '-p', f'{name}:=best_effort'])
    assert profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert received == 20


def test_bad_qos_override_is_one_line_naming_it(ros_context):
    name = 'qos_overrides./motor/encoder.subscription.reliability'
    with pytest.raises(ParameterError, match='qos_overrides./motor/encoder.subscription.reliability'):
        EstimatorNode(context=ros_context, cli_args=['--ros-args', '-p', f'{name}:=sometimes'])


def test_only_overrides_no_endpoint_takes_are_reported_ignored(ros_context, monkeypatch):
    reported = []
    monkeypatch.setattr(EstimatorNode, 'warn_ignored', lambda self, names: reported.append(sorted(names)))
    used = 'qos_overrides./motor/encoder.subscription.depth'
    unused = 'qos_overrides./nowhere.subscription.depth'
    node = EstimatorNode(context=ros_context, cli_args=['--ros-args', '-p', f'{used}:=50', '-p', f'{unused}:=5'])
    try:
        assert node.encoder_sub.qos_profile.depth == 50
        assert reported == [[unused]]
    finally:
        node.destroy_node()
