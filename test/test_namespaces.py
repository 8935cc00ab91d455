"""Two estimator-controller pairs in two namespaces (``__ns:=/a``, ``__ns:=/b``), through rclpy in one process:
each controller answers only its own estimator (no crosstalk), every topic of the graph resolves under the
namespace, and /diagnostics tells the nodes apart by fully qualified name. Without a namespace the topics are
the documented defaults. Issue: absolute names kept a second estimator on /rukf/state_estimate, mixed with the
first at the controller, and both reported the status 'rukf_ros: rukf_estimator'."""
from ros_helpers import Probe, overrides
from sensor_msgs.msg import JointState

from rukf_ros.nodes import topics
from rukf_ros.nodes.controller import ControllerNode
from rukf_ros.nodes.joint_state import joint_state, stamp_ns
from rukf_ros.nodes.rukf_estimator import EstimatorNode

SAMPLES = 40
ORIGIN = {'/a': 1_000_000_000, '/b': 700_000_000_000}     # stamps tell the two streams apart


def _pair(context, namespace):
    args = ['--ros-args', '-r', f'__ns:={namespace}']
    estimator = EstimatorNode(context=context, cli_args=args,
                              parameter_overrides=overrides(estimator='ukf', torque_source='effort'))
    controller = ControllerNode(context=context, cli_args=args)
    return estimator, controller


def test_two_pairs_in_two_namespaces_do_not_mix(ros_context):
    nodes = {ns: _pair(ros_context, ns) for ns in ORIGIN}
    probe = Probe(ros_context, *[n for pair in nodes.values() for n in pair])
    try:
        commands = {ns: probe.collect(f'{ns}/motor/torque_command', JointState) for ns in ORIGIN}
        encoders = {ns: probe.publisher(f'{ns}/motor/encoder', JointState) for ns in ORIGIN}
        for ns in ORIGIN:
            probe.wait_for_match(f'{ns}/motor/encoder')
        estimator_a, controller_a = nodes['/a']
        assert probe.spin_until(lambda: all(
            est.estimate_pub.get_subscription_count() >= 1 and est.friction_pub.get_subscription_count() >= 1
            for est, _ in nodes.values()))
        assert estimator_a.estimate_pub.get_subscription_count() == 1     # its own controller only
        for k in range(SAMPLES):
            for ns, origin in ORIGIN.items():
                encoders[ns].publish(joint_state(origin + k * 1_000_000, ['motor_joint'], position=[0.001 * k],
                                                 effort=[0.0]))
        assert probe.spin_until(lambda: all(len(commands[ns]) >= SAMPLES for ns in ORIGIN))
        probe.spin_for(0.2)
        for ns, origin in ORIGIN.items():
            stamps = sorted(stamp_ns(m.header.stamp) for m in commands[ns])
            assert stamps == [origin + k * 1_000_000 for k in range(SAMPLES)], ns
            estimator, controller = nodes[ns]
            assert controller.counters.received[topics.STATE_ESTIMATE] == SAMPLES
            assert estimator.encoder_topic == f'{ns}/motor/encoder'
            assert {p.topic_name for p in estimator.publishers} >= {f'{ns}/rukf/state_estimate',
                                                                     f'{ns}/rukf/friction_parameters',
                                                                     '/diagnostics'}
            for node, name in ((estimator, 'rukf_estimator'), (controller, 'controller')):
                assert node.diagnostics.build().status[0].name == f'rukf_ros: {ns}/{name}'
    finally:
        probe.close()


def test_without_a_namespace_the_topics_are_the_documented_defaults(ros_context):
    estimator = EstimatorNode(context=ros_context)
    try:
        names = {p.topic_name for p in estimator.publishers} | {s.topic_name for s in estimator.subscriptions}
        assert {topics.ENCODER, topics.TORQUE_COMMAND, topics.STATE_ESTIMATE, topics.FRICTION_PARAMETERS,
                topics.DIAGNOSTICS} <= names
    finally:
        estimator.destroy_node()
