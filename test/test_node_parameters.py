"""Parameter declaration and validation shared by the nodes: descriptors, start-up rejection,
runtime ``set_parameters`` (direct and through the ROS service), config files."""
import subprocess

import pytest
import yaml
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from ros_helpers import CONFIG, TIMEOUT, Probe, overrides
from rukf_ros.runner.processes import child_environment, node_command
from rukf_ros.nodes import controller, motor_sim, rukf_estimator
from rukf_ros.nodes.parameters import ParameterError, ParameterSpec, declare_validated

SPECS = (
    ParameterSpec('gain', 2.0, 'a runtime gain', minimum=0.0, maximum=10.0, runtime=True),
    ParameterSpec('rate', 100.0, 'fixed at start-up', positive=True, maximum=1e4),
    ParameterSpec('mode', 'a', 'a choice', choices=('a', 'b'), runtime=True),
    ParameterSpec('weights', [1.0, 2.0, 3.0], 'three weights', minimum=0.0, length=3, runtime=True),
    ParameterSpec('names', [], 'a list of strings', runtime=True),
    ParameterSpec('low', 1.0, 'must stay below high', runtime=True, minimum=0.0, maximum=100.0),
    ParameterSpec('high', 2.0, 'must stay above low', runtime=True, minimum=0.0, maximum=100.0),
)


def _cross(values):
    return "'low' must be < 'high'" if values['low'] >= values['high'] else None


def _node(context, **values):
    node = Node('param_test', context=context, parameter_overrides=overrides(**values))
    changes = []
    try:
        params = declare_validated(node, SPECS, cross_check=_cross, apply=changes.append)
    except Exception:
        node.destroy_node()
        raise
    return node, params, changes


def test_descriptors_carry_range_description_and_read_only(ros_context):
    node, params, _ = _node(ros_context)
    try:
        gain = node.describe_parameter('gain')
        assert gain.floating_point_range[0].from_value == 0.0
        assert gain.floating_point_range[0].to_value == 10.0
        assert not gain.read_only and 'runtime gain' in gain.description
        rate = node.describe_parameter('rate')
        assert rate.read_only
        assert node.describe_parameter('names').type == ParameterType.PARAMETER_STRING_ARRAY
        assert params == {'gain': 2.0, 'rate': 100.0, 'mode': 'a', 'weights': [1.0, 2.0, 3.0],
                          'names': [], 'low': 1.0, 'high': 2.0}
    finally:
        node.destroy_node()


@pytest.mark.parametrize('name, value, expected', [
    ('gain', 11.0, 'gain'),            # outside the descriptor range
    ('rate', 0.0, 'rate'),             # zero excluded by positive=True
    ('rate', float('nan'), 'rate'),
    ('mode', 'c', 'mode'),
    ('weights', [1.0, 2.0], 'weights'),
    ('weights', [1.0, -2.0, 3.0], 'weights'),
    ('gain', 'fast', 'gain'),          # wrong type
])
def test_invalid_start_up_value_raises_naming_the_parameter(ros_context, name, value, expected):
    with pytest.raises(ParameterError) as info:
        _node(ros_context, **{name: value})
    message = str(info.value)
    assert f"'{expected}'" in message and '\n' not in message


def test_cross_check_at_start_up(ros_context):
    with pytest.raises(ParameterError, match="'low' must be < 'high'"):
        _node(ros_context, low=5.0, high=4.0)


def test_runtime_changes_accepted_applied_or_rejected_with_reason(ros_context):
    node, params, changes = _node(ros_context)
    try:
        ok, = node.set_parameters([Parameter('gain', value=3.5)])
        assert ok.successful and params['gain'] == 3.5 and changes == [{'gain': 3.5}]

        bad, = node.set_parameters([Parameter('gain', value=-1.0)])
        assert not bad.successful and 'gain' in bad.reason
        bad, = node.set_parameters([Parameter('mode', value='z')])
        assert not bad.successful and 'mode' in bad.reason
        bad, = node.set_parameters([Parameter('rate', value=50.0)])
        assert not bad.successful and 'rate' in bad.reason          # read-only
        bad, = node.set_parameters([Parameter('low', value=3.0)])
        assert not bad.successful and "'low'" in bad.reason          # cross-check with high = 2
        ok, = node.set_parameters([Parameter('names', value=['x', 'y'])])
        assert ok.successful and params['names'] == ['x', 'y']
        assert params['gain'] == 3.5 and params['rate'] == 100.0 and params['low'] == 1.0
        assert node.get_parameter('gain').value == 3.5
    finally:
        node.destroy_node()


def test_runtime_change_through_the_parameter_service(ros_context):
    from rclpy.parameter_client import AsyncParameterClient
    node, params, changes = _node(ros_context)
    probe = Probe(ros_context, node)
    try:
        client = AsyncParameterClient(probe.node, 'param_test')
        assert client.wait_for_services(timeout_sec=TIMEOUT)
        future = client.set_parameters([Parameter('gain', value=4.0),
                                        Parameter('gain', value=40.0)])
        assert probe.spin_until(future.done)
        first, second = future.result().results
        assert first.successful and params['gain'] == 4.0
        assert not second.successful and 'gain' in second.reason
    finally:
        probe.close()


@pytest.mark.parametrize('module, specs', [
    ('motor_sim', motor_sim.PARAMETERS),
    ('rukf_estimator', rukf_estimator.CONFIG_PARAMETERS + rukf_estimator.NODE_PARAMETERS),
    ('controller', controller.PARAMETERS),
])
def test_config_file_matches_the_declared_parameters(module, specs):
    """Every parameter is in config/<node>.yaml with its declared default and type, and back."""
    data = yaml.safe_load((CONFIG / f'{module}.yaml').read_text())
    values = data[module]['ros__parameters']
    declared = {spec.name: spec.default for spec in specs}
    assert set(values) == set(declared)
    for name, default in declared.items():
        assert values[name] == default, name
        assert type(values[name]) is type(default), f'{name}: YAML type differs from the declaration'


@pytest.mark.parametrize('module, argument, name', [
    ('motor_sim', 'sample_rate:=-5.0', 'sample_rate'),
    ('rukf_estimator', 'estimator:=kalman', 'estimator'),
    ('controller', 'zero_torque_timeout:=0.01', 'zero_torque_timeout'),
])
def test_node_process_exits_non_zero_with_one_line_naming_the_parameter(module, argument, name):
    argv = node_command(module, params_files=[CONFIG / f'{module}.yaml'], ros_args=['-p', argument])
    result = subprocess.run(argv, capture_output=True, text=True, timeout=TIMEOUT,
                            env=child_environment())
    assert result.returncode == 2
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and name in lines[0] and lines[0].startswith(module), result.stderr
