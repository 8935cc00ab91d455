"""The install layout `ros2 run` relies on: colcon build in a temporary workspace, the package prefix
resolved through ament_index_python (as `ros2 run` does) from the environment install/setup.bash
sets, the node executables under lib/rukf_ros/, and one of them answering on its topic."""
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from ros_helpers import REPO, TIMEOUT, Probe
from sensor_msgs.msg import JointState

from rukf_ros.nodes import topics
from rukf_ros.nodes.stats import find_stats

EXECUTABLES = ('motor_sim', 'rukf_estimator', 'controller', 'recorder', 'estimation_container', 'closed_loop_container',
               'fused_loop', 'rukf-closed-loop')
NOT_SOURCE = ('.venv', '.git', 'runs', 'build', 'install', 'log', 'bags', '*.egg-info',
              '__pycache__', '.pytest_cache', 'out')


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    root = tmp_path_factory.mktemp('colcon_ws')
    shutil.copytree(REPO, root / 'src' / 'rukf_ros', ignore=shutil.ignore_patterns(*NOT_SOURCE))
    colcon = Path(sys.executable).with_name('colcon')
    result = subprocess.run(
        [str(colcon), 'build', '--base-paths', 'src', '--build-base', 'build',
         '--install-base', 'install', '--event-handlers', 'console_direct-'],
        cwd=root, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    return root


@pytest.fixture(scope='module')
def setup_env(workspace):
    """The environment after `. install/setup.bash` (on top of this one)."""
    dump = subprocess.run(['bash', '-c', 'set +u; . install/setup.bash && env -0'],
                          cwd=workspace, capture_output=True, timeout=60, check=True).stdout
    env = dict(item.split('=', 1) for item in dump.decode().split('\0') if '=' in item)
    return env


def test_executables_are_installed_where_ros2_run_looks(workspace, setup_env, monkeypatch):
    install_prefix = workspace / 'install' / 'rukf_ros'
    assert str(install_prefix) in setup_env['AMENT_PREFIX_PATH'].split(os.pathsep)
    monkeypatch.setenv('AMENT_PREFIX_PATH', setup_env['AMENT_PREFIX_PATH'])
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    prefix = Path(get_package_prefix('rukf_ros'))
    assert prefix == install_prefix
    for name in EXECUTABLES:
        exe = prefix / 'lib' / 'rukf_ros' / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe
    share = Path(get_package_share_directory('rukf_ros'))
    for name in ('motor_sim', 'rukf_estimator', 'controller'):
        assert (share / 'config' / f'{name}.yaml').is_file()
    # The installed executables import the installed package, not the source tree.
    where = subprocess.run([sys.executable, '-c', 'import rukf_ros; print(rukf_ros.__file__)'],
                           env=setup_env, cwd=workspace, capture_output=True, text=True,
                           check=True).stdout
    assert Path(where.strip()).is_relative_to(install_prefix)


def test_installed_node_starts_and_answers_on_its_topic(workspace, setup_env, ros_context):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    env = dict(setup_env)
    saved = os.environ.get('AMENT_PREFIX_PATH')
    os.environ['AMENT_PREFIX_PATH'] = env['AMENT_PREFIX_PATH']
    try:
        exe = Path(get_package_prefix('rukf_ros')) / 'lib' / 'rukf_ros' / 'motor_sim'
        params = Path(get_package_share_directory('rukf_ros')) / 'config' / 'motor_sim.yaml'
    finally:
        if saved is None:
            del os.environ['AMENT_PREFIX_PATH']
        else:
            os.environ['AMENT_PREFIX_PATH'] = saved
    probe = Probe(ros_context)
    encoder = probe.collect(topics.ENCODER, JointState)
    process = subprocess.Popen([str(exe), '--ros-args', '--params-file', str(params),
                                '-p', 'real_time_factor:=1.0'],
                               env=env, cwd=workspace, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert probe.spin_until(lambda: len(encoder) >= 5 or process.poll() is not None, TIMEOUT)
        assert len(encoder) >= 5, process.stderr.read() if process.poll() is not None else ''
        assert list(encoder[0].name) == ['motor_joint']
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=TIMEOUT)
    finally:
        if process.poll() is None:
            process.kill()
        probe.close()
    assert process.returncode == 0, err
    stats = find_stats(out)
    assert stats['node'] == 'motor_sim' and stats['published'][topics.ENCODER] >= 5


# -- launch/closed_loop.launch.py ------------------------------------------------------------------------
# The ROS 2 launch packages are not installable here, so the installed launch file is checked without
# them: it compiles, imports only names the Jazzy launch / launch_ros API has, and its description is
# generated with stand-ins that take the arguments of the real classes (keyword-only where those are),
# for every combination of its boolean arguments. What it names must exist in the colcon install.

LAUNCH_FILE = 'closed_loop.launch.py'
#: The Jazzy API names the launch file may import (launch 3.4, launch_ros 0.26).
LAUNCH_API = {
    'launch': {'LaunchDescription'},
    'launch.actions': {'DeclareLaunchArgument', 'OpaqueFunction', 'GroupAction', 'LogInfo', 'RegisterEventHandler',
                       'Shutdown'},
    'launch.event_handlers': {'OnProcessExit'},
    'launch.conditions': {'IfCondition', 'UnlessCondition'},
    'launch.substitutions': {'LaunchConfiguration', 'PathJoinSubstitution', 'PythonExpression',
                             'TextSubstitution'},
    'launch_ros.actions': {'Node'},
    'launch_ros.substitutions': {'FindPackageShare'},
}


class _LaunchDescription:
    def __init__(self, initial_entities=None, *, deprecated_reason=None):
        self.entities = list(initial_entities or [])


class _DeclareLaunchArgument:
    def __init__(self, name, *, default_value=None, description=None, choices=None, **kwargs):
        self.name, self.default_value, self.description, self.choices = name, default_value, description, choices


class _OpaqueFunction:
    def __init__(self, *, function, args=None, kwargs=None, **left_over_kwargs):
        self.function, self.args, self.kwargs = function, list(args or []), dict(kwargs or {})


class _LaunchConfiguration:
    def __init__(self, variable_name, *, default=None):
        self.variable_name = variable_name

    def perform(self, context):
        return context.launch_configurations[self.variable_name]


class _PathJoinSubstitution:
    def __init__(self, substitutions):
        self.substitutions = list(substitutions)


class _FindPackageShare:
    def __init__(self, package):
        self.package = package


class _Node:
    def __init__(self, *, executable, package=None, name=None, namespace=None, exec_name=None, parameters=None,
                 remappings=None, ros_arguments=None, arguments=None, **kwargs):
        self.executable, self.package, self.name, self.parameters = executable, package, name, list(parameters or [])


class _RegisterEventHandler:
    def __init__(self, event_handler, **kwargs):
        self.event_handler = event_handler


class _OnProcessExit:
    def __init__(self, *, target_action=None, on_exit, **kwargs):
        self.target_action, self.on_exit = target_action, on_exit


class _Shutdown:
    def __init__(self, *, reason='reason not given', **kwargs):
        self.reason = reason


class _Context:
    def __init__(self, values):
        self.launch_configurations = dict(values)


STAND_INS = {'LaunchDescription': _LaunchDescription, 'DeclareLaunchArgument': _DeclareLaunchArgument,
             'OpaqueFunction': _OpaqueFunction, 'LaunchConfiguration': _LaunchConfiguration,
             'PathJoinSubstitution': _PathJoinSubstitution, 'FindPackageShare': _FindPackageShare,
             'Node': _Node, 'RegisterEventHandler': _RegisterEventHandler, 'OnProcessExit': _OnProcessExit,
             'Shutdown': _Shutdown}


@pytest.fixture(scope='module')
def installed_share(workspace, setup_env):
    saved = os.environ.get('AMENT_PREFIX_PATH')
    os.environ['AMENT_PREFIX_PATH'] = setup_env['AMENT_PREFIX_PATH']
    try:
        from ament_index_python.packages import get_package_prefix, get_package_share_directory
        return Path(get_package_share_directory('rukf_ros')), Path(get_package_prefix('rukf_ros'))
    finally:
        if saved is None:
            del os.environ['AMENT_PREFIX_PATH']
        else:
            os.environ['AMENT_PREFIX_PATH'] = saved


@pytest.fixture
def launch_module(installed_share, monkeypatch):
    """The installed launch file, imported with stand-ins for the launch packages."""
    share, _ = installed_share
    return _load_launch(share / 'launch' / LAUNCH_FILE, monkeypatch)


@pytest.fixture
def source_launch_module(monkeypatch):
    """The source tree's launch file, imported with the same stand-ins (no colcon build needed)."""
    return _load_launch(REPO / 'launch' / LAUNCH_FILE, monkeypatch)


def _load_launch(path: Path, monkeypatch):
    import importlib.util
    import types
    for module_name, names in LAUNCH_API.items():
        module = types.ModuleType(module_name)
        for name in names:
            setattr(module, name, STAND_INS.get(name, object))
        monkeypatch.setitem(sys.modules, module_name, module)
    monkeypatch.setitem(sys.modules, 'launch_ros', types.ModuleType('launch_ros'))
    spec = importlib.util.spec_from_file_location('closed_loop_launch', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _resolve(item, share: Path) -> Path:
    assert isinstance(item, _PathJoinSubstitution), item
    first, *rest = item.substitutions
    assert isinstance(first, _FindPackageShare) and first.package == 'rukf_ros'
    return share.joinpath(*rest)


def _launched(module, **values):
    """The actions the launch file returns for ``values``; like ros2 launch, a value outside an argument's
    ``choices`` is refused before the file sees it."""
    description = module.generate_launch_description()
    arguments = [e for e in description.entities if isinstance(e, _DeclareLaunchArgument)]
    for argument in arguments:
        if argument.choices and argument.name in values and values[argument.name] not in argument.choices:
            raise ValueError(f'argument {argument.name}:={values[argument.name]!r} not in {argument.choices}')
    declared = {e.name: e.default_value for e in arguments}
    (opaque,) = [e for e in description.entities if isinstance(e, _OpaqueFunction)]
    return opaque.function(_Context({**declared, **values}), *opaque.args, **opaque.kwargs)


def _launched_nodes(module, **values):
    return [action for action in _launched(module, **values) if isinstance(action, _Node)]


def test_launch_file_is_installed_compiles_and_uses_only_the_launch_api(workspace, installed_share):
    import ast
    share, _ = installed_share
    installed = share / 'launch' / LAUNCH_FILE
    assert installed.read_text() == (REPO / 'launch' / LAUNCH_FILE).read_text()
    tree = ast.parse(installed.read_text(), str(installed))
    compile(tree, str(installed), 'exec')
    used = [(node.module, alias.name) for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
            for alias in node.names if node.module.split('.')[0] in ('launch', 'launch_ros')]
    assert used and all(name in LAUNCH_API.get(module, ()) for module, name in used), used


@pytest.mark.parametrize('record', ['true', 'false'])
@pytest.mark.parametrize('use_sim_time', ['true', 'false'])
def test_launch_file_starts_the_main_jobs_graph_from_the_install(launch_module, installed_share, record,
                                                                 use_sim_time):
    import yaml
    share, prefix = installed_share
    nodes = _launched_nodes(launch_module, record=record, use_sim_time=use_sim_time, estimator='ukf',
                            horizon='8', output='bags/launched')
    names = [n.executable for n in nodes]
    assert names == (['recorder'] if record == 'true' else []) + ['rukf_estimator', 'controller', 'motor_sim']
    sim_time = use_sim_time == 'true'
    for node in nodes:
        assert node.package == 'rukf_ros' and node.name == node.executable
        exe = prefix / 'lib' / 'rukf_ros' / node.executable
        assert exe.is_file() and os.access(exe, os.X_OK), exe
        config_file, overrides = node.parameters
        path = _resolve(config_file, share)
        assert path.is_file(), path
        declared = yaml.safe_load(path.read_text())[node.name]['ros__parameters']
        assert set(overrides) <= set(declared) | {'use_sim_time'}, set(overrides) - set(declared)
        if node.name != 'motor_sim':
            assert overrides['use_sim_time'] is sim_time
    by_name = {n.name: n.parameters[1] for n in nodes}
    assert by_name['rukf_estimator']['estimator'] == 'ukf' and by_name['rukf_estimator']['horizon'] == 8
    sim = by_name['motor_sim']
    assert sim['publish_clock'] is sim_time and sim['real_time_factor'] == 1.0 and sim['duration'] == 0.0
    # motor_sim waits only for subscribers that exist in this graph (no runner monitor here).
    waits = dict(entry.rsplit(':', 1) for entry in sim['wait_for_subscribers'])
    extra = 1 if record == 'true' else 0
    assert waits.pop('/motor/encoder') == str(1 + extra)
    # The estimator takes the applied torque from the encoder's effort: motor_sim (and a recorder) read commands.
    assert by_name['rukf_estimator']['torque_source'] == 'effort'
    assert waits.pop('/motor/torque_command') == str(1 + extra)
    assert waits.pop('/clock', None) == (str(2 + 2 * extra) if sim_time else None)   # a recorder: its time source too
    for topic in ('/motor/true_state', '/controller/reference'):
        assert waits.pop(topic, None) == (str(extra) if extra else None)
    if record == 'true':
        assert by_name['recorder']['output'] == 'bags/launched'


def test_launch_file_refuses_contradictory_arguments(launch_module):
    with pytest.raises(ValueError, match='record'):
        _launched_nodes(launch_module, record='maybe')
    with pytest.raises(ValueError, match='real_time_factor'):
        _launched_nodes(launch_module, use_sim_time='false', real_time_factor='0.0')
    lock_step = {n.name: n.parameters[1] for n in _launched_nodes(launch_module, real_time_factor='0.0')}
    assert lock_step['motor_sim']['real_time_factor'] == 0.0
    assert 'torque_wait' not in lock_step['rukf_estimator']        # lock-step keeps the torque wait


@pytest.mark.parametrize('record', ['true', 'false'])
def test_any_node_exiting_shuts_the_launch_down(source_launch_module, record):
    """motor_sim finishing (duration) or any node dying ends the run: one OnProcessExit -> Shutdown per node
    (before, the launch, recorder, estimator and controller ran on after motor_sim had finished)."""
    actions = _launched(source_launch_module, record=record, real_time_factor='0.0', duration='10.0')
    nodes = [a for a in actions if isinstance(a, _Node)]
    handlers = [a.event_handler for a in actions if isinstance(a, _RegisterEventHandler)]
    assert all(isinstance(h, _OnProcessExit) for h in handlers)
    assert sorted(id(h.target_action) for h in handlers) == sorted(id(n) for n in nodes)
    for handler in handlers:
        (shutdown,) = handler.on_exit
        assert isinstance(shutdown, _Shutdown) and handler.target_action.name in shutdown.reason


@pytest.mark.parametrize('name, text', [('horizon', 'abc'), ('horizon', '0'), ('horizon', '2.5'),
                                        ('real_time_factor', 'fast'), ('real_time_factor', '-1'),
                                        ('duration', 'abc'), ('duration', 'nan'), ('estimator', 'kalman'),
                                        ('record', 'maybe'), ('use_sim_time', 'yes')])
def test_bad_launch_arguments_are_refused_naming_them(source_launch_module, name, text):
    with pytest.raises(ValueError, match=f'{name}:={text!r}'.replace('.', r'\.')):
        _launched_nodes(source_launch_module, **{name: text})


def test_booleans_accept_the_capitalised_spelling(source_launch_module):
    nodes = _launched_nodes(source_launch_module, use_sim_time='True', record='False')
    assert [n.name for n in nodes] == ['rukf_estimator', 'controller', 'motor_sim']
    assert all(n.parameters[1]['use_sim_time'] is True for n in nodes if n.name != 'motor_sim')
    nodes = _launched_nodes(source_launch_module, use_sim_time='False', record='True')
    assert nodes[0].name == 'recorder' and nodes[1].parameters[1]['use_sim_time'] is False


def test_launch_arguments_are_documented(launch_module):
    import re
    doc = (REPO / 'docs' / 'launch.md').read_text()
    description = launch_module.generate_launch_description()
    arguments = [e for e in description.entities if isinstance(e, _DeclareLaunchArgument)]
    assert {a.name for a in arguments} >= {'estimator', 'horizon', 'use_sim_time', 'record', 'output'}
    for argument in arguments:
        row = re.search(rf'^\| `{argument.name}` \| `{re.escape(argument.default_value)}` \|', doc, re.MULTILINE)
        assert row, f'docs/launch.md has no row "| `{argument.name}` | `{argument.default_value}` |"'
    assert 'checked statically' in doc
