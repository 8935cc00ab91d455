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
from sensor_msgs.msg import JointState

from ros_helpers import REPO, TIMEOUT, Probe
from rukf_ros.nodes import topics
from rukf_ros.nodes.stats import find_stats

EXECUTABLES = ('motor_sim', 'rukf_estimator', 'controller', 'recorder', 'rukf-closed-loop')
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
