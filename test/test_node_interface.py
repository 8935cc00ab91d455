"""The nodes as a ROS user meets them: ``ros2 param dump/get`` through the rcl_interfaces services and
loading the dump back, endpoints against the tables docs/ros_interface.md is generated from, the
start-up line, /diagnostics stamps on the graph's clock, and what is advertised."""
import math
import shutil

import pytest
import yaml
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from ros_helpers import CONFIG, TIMEOUT, Probe, overrides
from rosgraph_msgs.msg import Clock

from rukf_ros.nodes import qos, topics
from rukf_ros.nodes.controller import ControllerNode
from rukf_ros.nodes.interface import NODES
from rukf_ros.nodes.motor_sim import MotorSimNode
from rukf_ros.nodes.recorder import Recorder
from rukf_ros.nodes.rukf_estimator import EstimatorNode

RCLPY_OWN = ('/rosout', '/parameter_events')


def _value(parameter_value):
    """A ParameterValue as ``ros2 param dump`` writes it (arrays as lists)."""
    value = parameter_value_to_python(parameter_value)
    return list(value) if hasattr(value, 'tolist') or isinstance(value, tuple) else value


def dump(probe: Probe, node_name: str) -> dict:
    """What ``ros2 param dump`` does: list_parameters, then ONE get_parameters for all names, nested
    at the dots, under ``<node>: ros__parameters``."""
    client = AsyncParameterClient(probe.node, node_name)
    assert client.wait_for_services(timeout_sec=TIMEOUT)
    listed = client.list_parameters()
    assert probe.spin_until(listed.done)
    names = sorted(listed.result().result.names)
    got = client.get_parameters(names)
    assert probe.spin_until(got.done)
    values = got.result().values
    assert len(values) == len(names), f'get_parameters answered {len(values)} of {len(names)} names'
    tree: dict = {}
    for name, value in zip(names, values):
        *path, leaf = name.split('.')
        branch = tree
        for part in path:
            branch = branch.setdefault(part, {})
        branch[leaf] = _value(value)
    return {node_name: {'ros__parameters': tree}}


def _cli(*files, **params):
    args = ['--ros-args']
    for path in files:
        args += ['--params-file', str(path)]
    for name, value in params.items():
        args += ['-p', f'{name}:={value}']
    return args


CASES = {
    'motor_sim': (MotorSimNode, {}),
    'rukf_estimator': (EstimatorNode, {}),
    'controller': (ControllerNode, {}),
    'recorder': (Recorder, None),      # output: a fresh bag directory
}


@pytest.mark.parametrize('name', sorted(CASES))
def test_param_dump_loads_back_and_gives_the_same_dump(ros_context, tmp_path, name):
    node_class, extra = CASES[name]
    params = {'output': str(tmp_path / 'bag')} if extra is None else extra

    def start(*files):
        return node_class(context=ros_context, cli_args=_cli(*files, **params))

    first = start(CONFIG / f'{name}.yaml')
    probe = Probe(ros_context, first)
    try:
        dumped = dump(probe, name)
        parameters = dumped[name]['ros__parameters']
        # Every declared parameter is there with a value (the empty lists included).
        for spec in node_class.PARAMETERS:
            assert spec.name in parameters, spec.name
        assert 'use_sim_time' in parameters
        path = tmp_path / 'dump.yaml'
        path.write_text(yaml.safe_dump(dumped), encoding='utf-8')
        if node_class is Recorder:
            first.writer.close()
            shutil.rmtree(tmp_path / 'bag')
        probe.nodes.remove(first)
        probe.executor.remove_node(first)
        first.destroy_node()
        second = probe.add(start(path))
        again = dump(probe, name)
        if node_class is Recorder:
            second.writer.close()
        assert again == dumped
    finally:
        probe.close()


@pytest.mark.parametrize('node_class, name, values', [
    (MotorSimNode, 'wait_for_subscribers', []),
    (Recorder, 'topics', []),
])
def test_param_get_of_an_empty_list_answers_it(ros_context, tmp_path, node_class, name, values):
    """``ros2 param get /motor_sim wait_for_subscribers`` said "Parameter not set"."""
    kwargs = {'output': str(tmp_path / 'bag')} if node_class is Recorder else {}
    node = node_class(context=ros_context, parameter_overrides=overrides(**kwargs))
    probe = Probe(ros_context, node)
    try:
        client = AsyncParameterClient(probe.node, node.get_name())
        assert client.wait_for_services(timeout_sec=TIMEOUT)
        got = client.get_parameters([name, 'use_sim_time'])
        assert probe.spin_until(got.done)
        answer = got.result().values
        assert len(answer) == 2 and list(answer[0].string_array_value) == values
        assert node.describe_parameter(name).read_only
        if node_class is Recorder:
            node.writer.close()
    finally:
        probe.close()


def _endpoints(entities, rclpy_own=RCLPY_OWN):
    return {(e.topic_name, f'{e.msg_type.__module__.split(".")[0]}/msg/{e.msg_type.__name__}',
             qos.describe(e.qos_profile))
            for e in entities if e.topic_name not in rclpy_own}


def _table(rows):
    return {(r.topic, r.type, qos.describe(qos.PROFILES[r.qos])) for r in rows}


@pytest.mark.parametrize('node_class, params, absent', [
    (MotorSimNode, {}, ()),
    (MotorSimNode, {'publish_clock': False}, (topics.CLOCK,)),
    (EstimatorNode, {'publish_window': True}, ()),
    (EstimatorNode, {}, (topics.SMOOTHED_WINDOW,)),
    (EstimatorNode, {'torque_source': 'effort'}, (topics.SMOOTHED_WINDOW, topics.TORQUE_COMMAND)),
    (ControllerNode, {}, ()),
])
def test_endpoints_are_the_documented_table(ros_context, node_class, params, absent):
    """docs/ros_interface.md is generated from PUBLISHES/SUBSCRIBES: they must be what the node creates
    (name, type, QoS), conditional topics only under their condition."""
    node = node_class(context=ros_context, parameter_overrides=overrides(**params))
    try:
        published = _table(r for r in node_class.publishes() if r.topic not in absent)
        assert _endpoints(node.publishers) == published
        assert _endpoints(node.subscriptions) == _table(r for r in node_class.SUBSCRIBES if r.topic not in absent)
    finally:
        node.destroy_node()


def test_smoothed_window_advertised_only_while_publish_window(ros_context):
    node = EstimatorNode(context=ros_context)
    probe = Probe(ros_context, node)
    try:
        def advertised():
            return topics.SMOOTHED_WINDOW in {p.topic_name for p in node.publishers}
        assert not advertised()
        assert node.set_parameters([Parameter('publish_window', value=True)])[0].successful
        assert advertised()
        assert probe.spin_until(lambda: probe.node.count_publishers(topics.SMOOTHED_WINDOW) == 1)
        assert node.set_parameters([Parameter('publish_window', value=False)])[0].successful
        assert not advertised()
        assert probe.spin_until(lambda: probe.node.count_publishers(topics.SMOOTHED_WINDOW) == 0)
    finally:
        probe.close()
    ukf = EstimatorNode(context=ros_context, parameter_overrides=overrides(estimator='ukf',
                                                                           publish_window=True))
    try:   # a UKF has no window to publish
        assert topics.SMOOTHED_WINDOW not in {p.topic_name for p in ukf.publishers}
    finally:
        ukf.destroy_node()


def test_motor_sim_stamps_diagnostics_with_the_simulated_time_it_publishes(ros_context):
    node = MotorSimNode(context=ros_context, parameter_overrides=overrides(start_time=100.0))
    try:
        stamp = node.diagnostics.build().header.stamp
        assert (stamp.sec, stamp.nanosec) == (100, 0)       # before the first sample: start_time
        node._publish_sample(7, 100_007_000_000)
        stamp = node.diagnostics.build().header.stamp
        assert (stamp.sec, stamp.nanosec) == (100, 7_000_000)
    finally:
        node.destroy_node()
    live = MotorSimNode(context=ros_context, parameter_overrides=overrides(publish_clock=False))
    try:   # no /clock: its node clock, like every other node
        before = live.get_clock().now().nanoseconds
        stamp = live.diagnostics.build().header.stamp
        assert before <= stamp.sec * 10**9 + stamp.nanosec <= live.get_clock().now().nanoseconds
    finally:
        live.destroy_node()


@pytest.mark.parametrize('node_class', [EstimatorNode, ControllerNode])
def test_other_nodes_stamp_diagnostics_on_their_node_clock(ros_context, node_class):
    """With use_sim_time the node clock is /clock's time: the same time base as motor_sim's stamps."""
    node = node_class(context=ros_context, parameter_overrides=overrides(use_sim_time=True))
    probe = Probe(ros_context, node)
    try:
        clock = probe.publisher(topics.CLOCK, Clock, qos.CLOCK_QOS)
        message = Clock()
        message.clock.sec = 42

        def at_42():
            clock.publish(message)
            return node.get_clock().now().nanoseconds == 42 * 10**9
        assert probe.spin_until(at_42)
        stamp = node.diagnostics.build().header.stamp
        assert (stamp.sec, stamp.nanosec) == (42, 0)
    finally:
        probe.close()


def test_every_node_says_what_it_runs_in_one_line(ros_context, tmp_path):
    cases = [
        (MotorSimNode, {}, ['1000 Hz', 'real_time_factor 1', topics.ENCODER, '/clock from start_time']),
        (EstimatorNode, {'horizon': 6}, ['rukf, horizon 6', topics.ENCODER, topics.STATE_ESTIMATE,
                                         'clock: wall time']),
        (EstimatorNode, {'estimator': 'ukf', 'use_sim_time': True}, ['ukf', 'simulated time']),
        (ControllerNode, {}, ['kp 144', topics.STATE_ESTIMATE, topics.TORQUE_COMMAND, 'clock:']),
        (Recorder, {'output': str(tmp_path / 'bag')}, ['recording 8 topics', str(tmp_path / 'bag')]),
    ]
    for node_class, params, expected in cases:
        node = node_class(context=ros_context, parameter_overrides=overrides(**params))
        try:
            line = node.startup_summary()
            assert '\n' not in line
            for text in expected:
                assert text in line, (text, line)
        finally:
            if node_class is Recorder:
                node.writer.close()
            node.destroy_node()


def test_every_node_class_is_documented():
    assert {cls.NODE_NAME for cls in NODES} == set(CASES)
    assert all(math.isfinite(len(cls.PARAMETERS)) and cls.PARAMETERS for cls in NODES)
