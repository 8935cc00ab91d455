"""The closed loop as separate processes on simulated time (lock-step): the runner's own summary,
checked against the truth motor_sim reports and against the message counts of every node."""
import json
import math
from pathlib import Path

import pytest

from rukf_ros.nodes import topics
from rukf_ros.runner import closed_loop, orchestration
from rukf_ros.runner.summary import COUNTED, summarise

SIM_SECONDS = 10.0


def _run(tmp_path, *extra):
    args = closed_loop.build_parser().parse_args(
        ['--duration', str(SIM_SECONDS), '--output', str(tmp_path / 'run'), '--quiet', *extra])
    return closed_loop.run(args)


@pytest.fixture(scope='module')
def summary(tmp_path_factory):
    return _run(tmp_path_factory.mktemp('e2e'), '--no-record')


def test_all_nodes_exit_cleanly_and_nothing_is_lost(summary):
    assert summary['exit_codes'] == {'motor_sim': 0, 'rukf_estimator': 0, 'controller': 0}
    assert summary['missing_stats'] == []
    samples = round(SIM_SECONDS * 1000)
    assert summary['duration_sim'] == pytest.approx(SIM_SECONDS)
    assert summary['late_commands'] == 0
    # Every subscriber got every message of every counted topic.
    assert summary['lost_total'] == 0
    by_pair = {(m['topic'], m['subscriber']): m for m in summary['messages']}
    for pair in [('/motor/encoder', 'rukf_estimator'), ('/motor/torque_command', 'motor_sim'),
                 ('/rukf/state_estimate', 'controller'),
                 ('/rukf/friction_parameters', 'controller'),
                 ('/motor/true_state', 'closed_loop_monitor'),
                 ('/controller/reference', 'closed_loop_monitor')]:
        assert by_pair[pair]['published'] == samples and by_pair[pair]['received'] == samples, pair
    # The estimator takes the applied torque from the encoder's effort: it does not subscribe the commands.
    assert ('/motor/torque_command', 'rukf_estimator') not in by_pair
    assert all(not d for d in summary['dropped'].values())
    assert closed_loop.succeeded(summary)


def test_estimates_converge_toward_the_truth(summary):
    truth = summary['alpha_true']
    assert truth == [0.3, 0.2, 0.02]
    initial_error = math.dist(summary['alpha_initial'], truth)
    final_error = math.dist(summary['alpha_final'], truth)
    assert final_error < 0.5 * initial_error, (summary['alpha_initial'], summary['alpha_final'])
    # Consistent, not overconfident: the truth is within a few reported standard deviations.
    for estimate, std, true in zip(summary['alpha_final'], summary['alpha_final_std'], truth):
        assert abs(estimate - true) < 5 * std, (estimate, std, true)
    assert summary['tracking_samples'] == round(SIM_SECONDS * 1000)
    assert summary['tracking_rms'] < 0.05                          # rad, reference amplitude ~1.6


def test_summary_is_written_and_printed(summary, capsys):
    closed_loop.print_summary(summary)
    out = capsys.readouterr().out
    assert 'tracking RMS' in out and 'alpha_hat final' in out and 'lost messages: 0' in out
    assert 'recording: none' in out
    written = json.loads((Path(summary['output']) / 'summary.json').read_text())
    assert written['lost_total'] == 0 and written['alpha_final'] == summary['alpha_final']


def test_main_job_with_the_recorder_as_fourth_process(tmp_path):
    summary = _run(tmp_path, '--duration', '2')   # the later --duration wins
    assert summary['exit_codes'] == {'motor_sim': 0, 'rukf_estimator': 0, 'controller': 0,
                                     'recorder': 0}
    recorded = {m['topic']: m for m in summary['messages'] if m['subscriber'] == 'recorder'}
    # Every topic of the bag: the counted data, the clock, and /diagnostics (listed, not counted).
    assert set(recorded) == set(COUNTED) | {topics.CLOCK, topics.DIAGNOSTICS}
    assert recorded.pop(topics.DIAGNOSTICS)['lost'] is None
    assert all(m['received'] == m['published'] == 2000 for m in recorded.values()), recorded
    assert summary['lost_total'] == 0
    bag = Path(summary['recording'])
    assert (bag / 'metadata.yaml').is_file() and list(bag.glob('*.mcap'))


def test_runner_accounting_reports_every_lost_message():
    """The summary's loss table from synthetic stats lines: one subscriber missed 3 samples."""
    stats = {
        'motor_sim': {'node': 'motor_sim', 'published': {'/motor/encoder': 100,
                                                         '/motor/true_state': 100},
                      'received': {'/motor/torque_command': 100}, 'dropped': {},
                      'sim_time': 0.1, 'wall_time': 0.2, 'samples': 100, 'late_commands': 0,
                      'truth': {'alpha': [0.3, 0.2, 0.02]}},
        'rukf_estimator': {'node': 'rukf_estimator', 'received': {'/motor/encoder': 97,
                                                                  '/motor/torque_command': 100},
                           'published': {'/rukf/state_estimate': 97}, 'dropped': {},
                           'final': {'alpha': [0.29, 0.21, 0.02], 'alpha_std': [0.01] * 3,
                                     'alpha_first': [0.15, 0.1, 0.01]}},
        'controller': {'node': 'controller', 'published': {'/motor/torque_command': 100},
                       'received': {'/rukf/state_estimate': 97}, 'dropped': {}},
    }
    monitor = {'tracking_rms': 0.01, 'tracking_max': 0.02, 'tracking_samples': 100,
               'received': {'/motor/true_state': 100}}
    summary = summarise(stats, monitor, {'motor_sim': 0}, 1.0, Path('out'), None)
    lost = {(m['topic'], m['subscriber']): m['lost'] for m in summary['messages'] if m['lost']}
    assert lost == {('/motor/encoder', 'rukf_estimator'): 3}
    assert summary['lost_total'] == 3 and not closed_loop.succeeded({**summary,
                                                                      'interrupted': False})
    assert summary['alpha_final'] == [0.29, 0.21, 0.02]
    assert summary['real_time_factor_achieved'] == pytest.approx(0.5)


def test_runner_accounting_keeps_watchdog_commands_apart():
    """After a wall-clock run the controller's watchdog goes on commanding zero torque to subscribers
    that have left: those commands are reported apart, not as losses; a missed answer still is."""
    def stats(received_by_sim, received_by_estimator):
        return {
            'motor_sim': {'node': 'motor_sim', 'published': {'/motor/encoder': 100},
                          'received': {'/motor/torque_command': received_by_sim}, 'dropped': {},
                          'sim_time': 0.1, 'wall_time': 0.1, 'samples': 100, 'late_commands': 0},
            'rukf_estimator': {'node': 'rukf_estimator', 'dropped': {},
                               'received': {'/motor/encoder': 100,
                                            '/motor/torque_command': received_by_estimator}},
            'controller': {'node': 'controller', 'published': {'/motor/torque_command': 100},
                           'received': {}, 'dropped': {}, 'watchdog_commands': 40},
        }
    monitor = {'tracking_rms': 0.01, 'tracking_max': 0.02, 'tracking_samples': 100, 'received': {}}
    # motor_sim got all 100 answers plus 3 watchdog commands before it left; the estimator 120.
    summary = summarise(stats(103, 120), monitor, {'motor_sim': 0}, 1.0, Path('out'), None)
    assert summary['lost_total'] == 0 and summary['watchdog_commands'] == 40
    summary = summarise(stats(98, 120), monitor, {'motor_sim': 0}, 1.0, Path('out'), None)
    lost = {(m['topic'], m['subscriber']): m['lost'] for m in summary['messages'] if m['lost']}
    assert lost == {('/motor/torque_command', 'motor_sim'): 2}


def test_runner_settings_and_expected_graph():
    assert orchestration.parse_settings(['controller.kp=50', 'motor_sim.seed=3']) == {
        'controller': {'kp': '50'}, 'motor_sim': {'seed': '3'}}
    with pytest.raises(SystemExit):
        orchestration.parse_settings(['kp=50'])
    assert orchestration.as_declared('controller', 'kp', '50') == '50.0'     # a double parameter
    assert orchestration.as_declared('motor_sim', 'seed', '3') == '3'        # an integer one
    subscribers, publishers = orchestration.expected_graph(record=True, sim_time=True)
    assert '/motor/encoder:2' in subscribers and '/clock:4' in subscribers   # the recorder's time source too
    assert '/motor/torque_command:2' in subscribers      # motor_sim and the recorder (torque from effort)
    assert '/motor/torque_command:1' in publishers
    subscribers, _ = orchestration.expected_graph(record=True, sim_time=True, torque_source='command')
    assert '/motor/torque_command:3' in subscribers      # the estimator too
    lock_step = orchestration.node_parameters(record=False, sim_time=True, real_time_factor=0.0, duration=1.0,
                                              startup_timeout=5.0)
    recorded = orchestration.node_parameters(record=True, sim_time=True, real_time_factor=0.0, duration=1.0,
                                             startup_timeout=5.0)
    assert lock_step['motor_sim']['clock_decimation'] == orchestration.LOCK_STEP_CLOCK_DECIMATION > 1
    assert recorded['motor_sim']['clock_decimation'] == 1     # the recorder's receive times need every tick
    assert lock_step['rukf_estimator']['torque_source'] == 'effort'
