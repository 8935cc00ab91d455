"""Parameter declaration and validation shared by the nodes: descriptors, start-up rejection,
runtime ``set_parameters`` (direct and through the ROS service), config files."""
import math
import subprocess
import time

import pytest
import yaml
from rcl_interfaces.msg import ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter
from ros_helpers import CONFIG, TIMEOUT, Probe, overrides

from rukf_ros.nodes import controller, motor_sim, parameters, recorder, rukf_estimator
from rukf_ros.nodes.parameters import ParameterError, ParameterSpec, declare_validated
from rukf_ros.runner.processes import child_environment, node_command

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
    ('recorder', recorder.PARAMETERS),
])
def test_config_file_matches_the_declared_parameters(module, specs):
    """Every parameter is in config/<node>.yaml with its declared default and type, and back
    (rclpy's use_sim_time may be there too)."""
    data = yaml.safe_load((CONFIG / f'{module}.yaml').read_text())
    values = data[module]['ros__parameters']
    values.pop('use_sim_time', None)
    declared = {spec.name: spec.default for spec in specs}
    missing, extra = sorted(set(declared) - set(values)), sorted(set(values) - set(declared))
    assert not missing and not extra, f'config/{module}.yaml lacks {missing}, has extra {extra}'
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


# -- the tables of the four nodes ---------------------------------------------------------------
NODE_CLASSES = (motor_sim.MotorSimNode, rukf_estimator.EstimatorNode, controller.ControllerNode,
                recorder.Recorder)


def _all_specs():
    return [(cls.NODE_NAME, spec) for cls in NODE_CLASSES for spec in cls.PARAMETERS]


@pytest.mark.parametrize('node, spec', _all_specs(), ids=lambda v: getattr(v, 'name', v))
def test_descriptor_ranges_are_honest(node, spec):
    """No ``Min value: -1e+300``: a strictly positive float starts at the smallest positive double
    (inclusive ranges: that is exactly "> 0"), an unbounded end is infinite, and the ends are the
    table's."""
    descriptor = parameters.descriptor(spec)
    for r in descriptor.floating_point_range:
        assert abs(r.from_value) != 1e300 and abs(r.to_value) != 1e300
        if spec.positive:
            assert r.from_value == math.ulp(0.0) == 5e-324 and '> 0' in descriptor.additional_constraints
        elif spec.minimum is not None:
            assert r.from_value == spec.minimum
        assert r.to_value == (math.inf if spec.maximum is None else spec.maximum)
    for r in descriptor.integer_range:
        assert r.from_value == (1 if spec.positive and not spec.minimum else spec.minimum)


def _spec(node_name, name):
    return next(spec for node, spec in _all_specs() if node == node_name and spec.name == name)


# (node, parameter, refused: a busy loop or a stalled filter at 1 kHz, accepted: the sensible end of its range)
BUSY_VALUES = [
    ('controller', 'watchdog_period', 1e-12, 1e-3),         # 1225 watchdog commands in 2 s at 90 % CPU
    ('controller', 'diagnostics_period', 1e-12, 0.01),
    ('rukf_estimator', 'diagnostics_period', 1e-12, 0.01),  # 650 diagnostics in 0.6 s, estimates 300 -> 55
    ('motor_sim', 'diagnostics_period', 1e-12, 0.01),
    ('rukf_estimator', 'max_gap', 5e-324, 0.01),            # every sample a gap: estimation stopped
    ('rukf_estimator', 'horizon', 200, 16),                 # h 50, M 5 already cost 189 ms per sample
    ('rukf_estimator', 'iterations', 20, 5),
    ('recorder', 'discovery_period', 1e-12, 0.01),          # a graph query per spin
    ('motor_sim', 'substep', 1e-300, 1e-7),                 # 1e297 substeps per sample
]


@pytest.mark.parametrize('node, name, refused, accepted', BUSY_VALUES, ids=[f'{n}.{p}' for n, p, *_ in BUSY_VALUES])
def test_periods_and_sizes_have_ranges_that_make_sense_at_1_khz(node, name, refused, accepted):
    spec = _spec(node, name)
    reason = spec.check(refused)
    assert reason is not None and 'must be' in reason, (name, refused)
    assert spec.check(accepted) is None, (name, accepted)


def test_a_busy_diagnostics_period_is_refused_at_runtime(ros_context):
    node = controller.ControllerNode(context=ros_context)
    try:
        bad, = node.set_parameters([Parameter('diagnostics_period', value=1e-12)])
        assert not bad.successful and 'diagnostics_period' in bad.reason
        ok, = node.set_parameters([Parameter('diagnostics_period', value=0.5)])
        assert ok.successful
    finally:
        node.destroy_node()


def test_strictly_positive_refuses_zero_and_accepts_the_tiniest_positive(ros_context):
    spec = ParameterSpec('tau', 1.0, 'a time constant', positive=True, maximum=10.0, runtime=True)
    node = Node('positive_test', context=ros_context)
    try:
        declare_validated(node, [spec])
        bad, = node.set_parameters([Parameter('tau', value=0.0)])
        assert not bad.successful and 'tau' in bad.reason
        ok, = node.set_parameters([Parameter('tau', value=1e-300)])
        assert ok.successful
    finally:
        node.destroy_node()


def test_an_integer_is_accepted_where_a_float_is_meant(ros_context):
    """J:=1, alpha:=[1, 0, 0] and ``ros2 param set ... 1`` as ROS users type them."""
    from rclpy.parameter_client import AsyncParameterClient
    node = motor_sim.MotorSimNode(context=ros_context, parameter_overrides=overrides(J=1, alpha=[1, 0, 0]))
    probe = Probe(ros_context, node)
    try:
        assert node.params['J'] == 1.0 and isinstance(node.params['J'], float)
        assert node.params['alpha'] == [1.0, 0.0, 0.0]
        assert node.get_parameter('J').type_ == Parameter.Type.DOUBLE
        assert node.truth.J == 1.0
        client = AsyncParameterClient(probe.node, 'motor_sim')
        assert client.wait_for_services(timeout_sec=TIMEOUT)
        future = client.set_parameters([Parameter('max_torque', value=20)])   # as `ros2 param set` sends it
        assert probe.spin_until(future.done)
        assert future.result().results[0].successful, future.result().results[0].reason
        assert node.params['max_torque'] == 20.0 and node.get_parameter('max_torque').type_ == Parameter.Type.DOUBLE
        bad = client.set_parameters([Parameter('max_torque', value=-3)])          # still range-checked
        assert probe.spin_until(bad.done) and not bad.result().results[0].successful
    finally:
        probe.close()


@pytest.mark.parametrize('node_class, given, closest', [
    (rukf_estimator.EstimatorNode, {'horizn': 8}, 'horizon'),
    (controller.ControllerNode, {'torque_limt': 1000.0}, 'torque_limit'),
    (motor_sim.MotorSimNode, {'samplerate': 10.0}, 'sample_rate'),
])
def test_unknown_parameters_are_refused_naming_the_closest(ros_context, node_class, given, closest):
    with pytest.raises(ParameterError) as info:
        node_class(context=ros_context, parameter_overrides=overrides(**given))
    message = str(info.value)
    (name,) = given
    assert f"'{name}'" in message and f"'{closest}'" in message and '\n' not in message


def test_rclpys_own_parameters_are_not_unknown(ros_context):
    node = controller.ControllerNode(context=ros_context, parameter_overrides=overrides(**{
        'use_sim_time': True, 'start_type_description_service': False,
        'qos_overrides./motor/torque_command.publisher.depth': 10}))
    try:
        assert node.get_parameter('use_sim_time').value is True
    finally:
        node.destroy_node()


# -- the estimator's parameters are its configuration's fields -----------------------------------
def test_every_configuration_field_is_a_node_parameter_with_its_default():
    import dataclasses

    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig
    from rukf_ros.settings import to_parameters
    declared = {spec.name: spec for spec in rukf_estimator.EstimatorNode.PARAMETERS}
    defaults = to_parameters(FrictionEstimatorConfig())
    for field in dataclasses.fields(FrictionEstimatorConfig):
        assert field.name in declared, f'{field.name} is not a parameter of the estimator node'
        assert declared[field.name].default == defaults[field.name], field.name
    assert set(rukf_estimator.NOISE_PARAMETERS) <= set(defaults)


def test_every_configuration_field_is_described():
    import dataclasses

    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig
    from rukf_ros.settings import described
    missing = [f.name for f in dataclasses.fields(FrictionEstimatorConfig) if not described(f)]
    assert not missing, f'give these fields a setting(...) (description, range): {missing}'


def test_a_new_configuration_field_becomes_a_parameter_by_itself():
    import dataclasses

    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig
    from rukf_ros.nodes.parameters import specs_from_settings
    from rukf_ros.settings import setting
    extended = dataclasses.make_dataclass(
        'Extended', [('iterations', int, setting(3, 'update iterations', minimum=1, maximum=10)),
                     ('undocumented', float, dataclasses.field(default=0.5))],
        bases=(FrictionEstimatorConfig,), frozen=True)
    specs = {spec.name: spec for spec in specs_from_settings(extended)}
    assert specs['iterations'].default == 3 and specs['iterations'].maximum == 10
    assert specs['undocumented'].default == 0.5 and 'undocumented' in specs['undocumented'].description
    assert set(specs) == {f.name for f in dataclasses.fields(extended)}


def test_the_offered_ranges_are_inside_what_the_configuration_accepts():
    """Every value a node accepts (each end of each range) builds a valid configuration; the
    ``none_as`` value (measurement_variance 0) means None."""
    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig
    from rukf_ros.settings import from_parameters, to_parameters
    base = to_parameters(FrictionEstimatorConfig())
    for spec in rukf_estimator.CONFIG_PARAMETERS:
        values = list(spec.choices)
        low = math.ulp(0.0) if spec.positive else spec.minimum
        values += [v for v in (low, spec.maximum) if v is not None]
        for value in values:
            if isinstance(spec.default, list):
                value = [float(value)] * len(spec.default)
            elif isinstance(spec.default, int):
                value = int(math.ceil(value))
            assert spec.check(value) is None, (spec.name, value)
            config = from_parameters(FrictionEstimatorConfig, {**base, spec.name: value})
            assert config is not None
    assert from_parameters(FrictionEstimatorConfig, base).measurement_variance is None
    assert from_parameters(FrictionEstimatorConfig, {**base, 'measurement_variance': 2e-6}).R == 2e-6


# -- the controller's and motor_sim's parameters are the core types' declarations ------------------
def test_the_core_types_declare_the_controller_and_motor_sim_parameters():
    """kp ... alpha_max and J, alpha, omega_s are the core's declarations themselves (one range, one default, one
    description: the node restates none of them), in the order the page lists them."""
    from rukf_ros.control.law import MODEL_INERTIA, MODEL_OMEGA_S, ControllerGains
    from rukf_ros.control.reference import PaperReference
    from rukf_ros.control.supervisor import Plausibility, WatchdogTimeouts
    from rukf_ros.dynamics.motor import MotorParameters
    from rukf_ros.settings import declarations
    tables = {'controller': controller.PARAMETERS, 'motor_sim': motor_sim.PARAMETERS}
    owners = {'controller': (ControllerGains, PaperReference, WatchdogTimeouts, Plausibility),
              'motor_sim': (MotorParameters,)}
    for node, classes in owners.items():
        rows = {spec.name: spec for spec in tables[node]}
        for cls in classes:
            for declared in declarations(cls):
                assert rows[declared.name] == declared, (node, cls.__name__, declared.name)
    rows = {spec.name: spec for spec in controller.PARAMETERS}
    assert rows['J'] is MODEL_INERTIA and rows['omega_s'] is MODEL_OMEGA_S
    # The constructor arguments of the supervisor's rules, the plant, the encoder, the drive and the publish gate.
    from rukf_ros.control import supervisor
    from rukf_ros.dynamics.drive import BRAKE_DAMPING
    from rukf_ros.dynamics.encoder import COUNTS_PER_REV
    from rukf_ros.dynamics.motor import PLANT_SUBSTEP
    from rukf_ros.motor_estimator.publish_gate import MAX_PUBLISH_AGE
    for declared in (supervisor.JUMP_THRESHOLD, supervisor.JUMP_CONFIRMATIONS, supervisor.MAX_ESTIMATE_AGE,
                     supervisor.WATCHDOG_LOG_PERIOD):
        assert rows[declared.name] is declared, declared.name
    sim_rows = {spec.name: spec for spec in motor_sim.PARAMETERS}
    for declared in (PLANT_SUBSTEP, COUNTS_PER_REV, BRAKE_DAMPING):
        assert sim_rows[declared.name] is declared, declared.name
    assert {spec.name: spec for spec in rukf_estimator.PARAMETERS}['max_publish_age'] is MAX_PUBLISH_AGE
    assert [spec.name for spec in controller.PARAMETERS][1:12] == [
        'kp', 'kd', 'torque_limit', 'compensation', 'compensation_velocity', 'feedforward', 'J', 'omega_s',
        'amplitude', 'envelope_hz', 'carrier_hz']


def test_the_controller_and_motor_sim_defaults_build_the_core_types():
    """Each node's defaults, read back as the core types, are those types' defaults (the node changes none)."""
    from rukf_ros.control.law import ControllerGains
    from rukf_ros.control.reference import PaperReference
    from rukf_ros.control.supervisor import Plausibility, WatchdogTimeouts
    from rukf_ros.dynamics.motor import MotorParameters
    from rukf_ros.settings import from_parameters
    controller_defaults = {spec.name: spec.default for spec in controller.PARAMETERS}
    for cls in (ControllerGains, PaperReference, WatchdogTimeouts, Plausibility):
        assert from_parameters(cls, controller_defaults) == cls(), cls.__name__
    sim_defaults = {spec.name: spec.default for spec in motor_sim.PARAMETERS}
    assert from_parameters(MotorParameters, sim_defaults) == MotorParameters()


# -- process start-up: what rcl cannot parse ----------------------------------------------------
@pytest.mark.parametrize('module, ros_args, expected', [
    ('rukf_estimator', ['--params-file', '/nonexistent/rukf_estimator.yaml'], 'params file'),
    ('rukf_estimator', ['--params-file', '{bad_yaml}'], 'params file'),
    ('rukf_estimator', ['-p', 'horizon:=[1,'], 'horizon'),
    ('controller', ['-p', 'kp:=[1, "a"]'], 'kp'),
    ('rukf_estimator', ['-p', 'horizn:=8'], "'horizon'"),
    ('controller', ['-p', 'torque_limt:=1000.0'], "'torque_limit'"),
    ('controller', ['-p', 'J:=1e-200'], "'J'"),             # used to end in a ZeroDivisionError traceback
    ('motor_sim', ['-p', 'J:=5e-7'], "'J'"),                # used to overflow its plant: OverflowError traceback
    # rclpy's own parameters, declared by rclpy's Node: used to be a 30-line traceback and exit code 1
    ('controller', ['-p', 'use_sim_time:=maybe'], "'use_sim_time'"),
    ('motor_sim', ['-p', 'use_sim_time:=1'], "'use_sim_time'"),
    ('rukf_estimator', ['-p', 'use_sim_time:=maybe'], "'use_sim_time'"),
    ('recorder', ['-p', 'use_sim_time:=1'], "'use_sim_time'"),
    ('controller', ['-p', 'start_type_description_service:=maybe'], "'start_type_description_service'"),
])
def test_bad_arguments_end_the_process_with_one_line_and_exit_code_2(tmp_path, module, ros_args, expected):
    bad_yaml = tmp_path / 'bad.yaml'
    bad_yaml.write_text('rukf_estimator:\n  ros__parameters:\n    horizon: [\n', encoding='utf-8')
    ros_args = [a.replace('{bad_yaml}', str(bad_yaml)) for a in ros_args]
    argv = node_command(module, ros_args=ros_args)
    result = subprocess.run(argv, capture_output=True, text=True, timeout=TIMEOUT, env=child_environment())
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and lines[0].startswith(module) and expected in lines[0], result.stderr


def test_a_started_node_logs_one_info_line_with_what_it_runs(tmp_path):
    from ros_helpers import start_node
    node = start_node('rukf_estimator', tmp_path, {'horizon': 6})
    try:
        log = tmp_path / 'rukf_estimator.log'
        deadline = time.monotonic() + TIMEOUT
        while 'horizon 6' not in log.read_text() and time.monotonic() < deadline and node.process.poll() is None:
            time.sleep(0.1)
        info = [line for line in log.read_text().splitlines() if '[INFO]' in line]
        assert len(info) == 1 and 'rukf, horizon 6' in info[0] and '/motor/encoder' in info[0], info
    finally:
        node.stop()


def test_the_robot_example_sets_declared_parameters_to_values_the_estimator_accepts():
    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
    values = yaml.safe_load((CONFIG / 'rukf_estimator_robot.yaml').read_text())['rukf_estimator']['ros__parameters']
    values.pop('use_sim_time', None)
    specs = {spec.name: spec for spec in rukf_estimator.CONFIG_PARAMETERS + rukf_estimator.NODE_PARAMETERS}
    assert set(values) <= set(specs), sorted(set(values) - set(specs))
    for name, value in values.items():
        assert specs[name].check(value) is None, (name, value)
    config_fields = {k: v for k, v in values.items() if k in FrictionEstimatorConfig.__dataclass_fields__}
    estimator = FrictionEstimator(FrictionEstimatorConfig.from_mapping(config_fields))
    assert estimator.config.estimate_omega_s and estimator.filter.mean.shape == (6,)


def test_the_unit_is_part_of_the_description_users_read():
    """A declaration's unit is its own field; `ros2 param describe` shows it after the description, as before."""
    kp = _spec('controller', 'kp')
    assert kp.unit == 'N m/rad' and parameters.descriptor(kp).description == 'proportional gain (N m/rad)'
    mode = _spec('controller', 'compensation_velocity')
    assert parameters.descriptor(mode).description == 'velocity at which friction is compensated (one of: estimate, ' \
        'reference)'
