"""End to end on a robot's stream (issue 22): a separate process publishes a 7-joint /joint_states BEST_EFFORT at
250 Hz (test/robot_joint_states.py); the estimator is started as ``ros2 run`` would start it, with
config/rukf_estimator_robot.yaml and ``-r /motor/encoder:=/joint_states``. With effort for the tracked joint the
friction parameters converge to the simulated truth; with the effort NaN (not reported) and no command topic,
the state is estimated, a WARN says why there are no friction parameters, and none are published.

Overrides on top of the robot file, for the suite's time only: ``estimator ukf`` and the true ``omega_s`` with
``estimate_omega_s false`` (the omega_s estimation needs tens of seconds of data; test_robot_omega_s covers it).
Lock-step: the stream waits for each estimate, so the assertions hold on a loaded machine."""
import json
import sys

from ros_helpers import CONFIG

from rukf_ros.runner.processes import NodeProcess, child_environment, node_command

SECONDS = 10.0
DRIVER = CONFIG.parent / 'test' / 'robot_joint_states.py'
TRUTH = (0.3, 0.2, 0.02)


def _run(tmp_path, *driver_args):
    estimator = NodeProcess('rukf_estimator', node_command(
        'rukf_estimator', {'estimator': 'ukf', 'estimate_omega_s': False, 'omega_s': 2.4},
        params_files=[CONFIG / 'rukf_estimator_robot.yaml'], ros_args=['-r', '/motor/encoder:=/joint_states']),
        tmp_path, child_environment())
    driver = NodeProcess('robot_driver', [sys.executable, str(DRIVER), str(SECONDS), *driver_args],
                         tmp_path, child_environment())
    try:
        assert driver.wait(timeout=900.0) == 0, driver.stderr_text()
    finally:
        driver.stop()
        assert estimator.stop() == 0, estimator.stderr_text()
    stream = json.loads(next(line for line in driver.lines if line.startswith('ROBOT_STREAM')).split(' ', 1)[1])
    return estimator.stats, stream, estimator.stderr_text()


def test_robot_stream_with_effort_converges_to_the_truth(tmp_path):
    stats, stream, log = _run(tmp_path)
    assert stats['received']['/joint_states'] == stats['estimates'] == stream['published'] >= SECONDS * 250
    assert stats['published']['/rukf/friction_parameters'] == stats['estimates']
    assert stats['samples_missed'] == 0 and not stats['dropped'] and stats['resets'] == 0
    alpha, alpha_std = stats['final']['alpha'], stats['final']['alpha_std']
    for value, std, truth in zip(alpha, alpha_std, TRUTH):
        assert abs(value - truth) <= 4 * std + 0.01, (alpha, alpha_std)


def test_robot_stream_without_effort_publishes_the_state_and_says_why(tmp_path):
    stats, stream, log = _run(tmp_path, '--no-effort')
    assert stats['received']['/joint_states'] == stream['published'] >= SECONDS * 250
    # Without the torque the model is off while the motor is driven hard: a few samples gated, none refused.
    assert stats['published']['/rukf/state_estimate'] == stats['estimates'] >= 0.9 * stream['published']
    assert set(stats['dropped']) <= {'/joint_states:outlier'}, stats['dropped']
    assert stats['published'].get('/rukf/friction_parameters', 0) <= 1     # the first: the configured prior
    assert stats['torque_unknown'] >= stats['estimates'] - 1
    assert "no torque for joint 'wrist_motor'" in log and '[WARN]' in log
