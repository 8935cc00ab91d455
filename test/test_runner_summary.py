"""The closed-loop summary's timing lines: late-command fraction and latency percentiles for paced runs; in
lock-step 'not applicable' instead of latencies of 0.000 ms (there every sample waits for its command)."""
import io
import math

from rukf_ros.runner.summary import print_summary, succeeded, summarise


def _stats(lock_step: bool):
    sim = {'node': 'motor_sim', 'published': {}, 'received': {}, 'dropped': {}, 'samples': 1001,
           'commands_due': 1000, 'late_commands': 25, 'lock_step': lock_step, 'wall_time': 1.0, 'sim_time': 1.0,
           'command_latency': {} if lock_step else {'p50': 4e-4, 'p99': 9e-4, 'max': 2e-3, 'count': 975},
           'truth': {'alpha': [0.3, 0.2, 0.02]},
           'pacing': {} if lock_step else {'samples': 1000, 'late': 12, 'late_fraction': 0.012, 'skipped': 2,
                                           'late_tolerance': 1e-4,
                                           'lateness': {'p50': 1.5e-5, 'p99': 3e-4, 'max': 2.5e-3}}}
    estimator = {'node': 'rukf_estimator', 'published': {}, 'received': {}, 'dropped': {},
                 'latency': {'p50': 0.0, 'p99': 0.0, 'max': 0.0, 'count': 1000} if lock_step else
                 {'p50': 3e-4, 'p99': 8e-4, 'max': 1e-3, 'count': 1000}}
    return {'motor_sim': sim, 'rukf_estimator': estimator}


def _printed(lock_step: bool) -> str:
    monitor = {'tracking_rms': 0.01, 'tracking_max': 0.02, 'tracking_samples': 1000, 'received': {}}
    summary = summarise(_stats(lock_step), monitor, {'motor_sim': 0}, 1.0, '/tmp/out', None)
    out = io.StringIO()
    print_summary(summary, out)
    return out.getvalue(), summary


def test_paced_run_reports_late_fraction_and_both_latencies():
    text, summary = _printed(lock_step=False)
    assert math.isclose(summary['late_fraction'], 0.025)
    assert 'late torque commands: 25 of 1000 (2.50 %)' in text
    assert 'encoder -> command latency (motor_sim, wall clock): p50 0.400 ms, p99 0.900 ms, max 2.000 ms' in text
    assert 'estimator latency' in text and 'not applicable' not in text
    assert ('samples late on their deadline (> 0.10 ms): 12 of 1000 (1.20 %), grid skipped ahead 2; '
            'lateness p50 0.015 ms, p99 0.300 ms, max 2.500 ms') in text
    assert summary['pacing']['skipped'] == 2


def test_lock_step_says_latency_is_not_applicable():
    text, _ = _printed(lock_step=True)
    assert 'latency: not applicable in lock-step' in text
    assert '0.000 ms' not in text


def _recorded_run(recorder_received: dict) -> dict:
    published = {'/clock': 3000, '/motor/encoder': 3000, '/diagnostics': 4}
    stats = {'motor_sim': {'node': 'motor_sim', 'published': published, 'received': {}, 'dropped': {},
                           'samples': 3000, 'sim_time': 3.0, 'wall_time': 1.0, 'lock_step': True},
             'controller': {'node': 'controller', 'published': {'/diagnostics': 3}, 'received': {}, 'dropped': {}},
             'recorder': {'node': 'recorder', 'published': {}, 'received': recorder_received, 'dropped': {}}}
    monitor = {'tracking_rms': 0.01, 'tracking_max': 0.02, 'tracking_samples': 3000, 'received': {}}
    summary = summarise(stats, monitor, {'motor_sim': 0, 'recorder': 0}, 1.0, '/tmp/out', None)
    summary['interrupted'] = False
    out = io.StringIO()
    print_summary(summary, out)
    return summary, out.getvalue()


def test_every_topic_of_the_bag_is_counted_and_a_lost_clock_tick_fails_the_run():
    # The recorder got 2952 of 3000 /clock ticks: listed, counted as lost, and the run fails.
    summary, text = _recorded_run({'/clock': 2952, '/motor/encoder': 3000, '/diagnostics': 7})
    rows = {m['topic']: m for m in summary['messages'] if m['subscriber'] == 'recorder'}
    assert rows['/clock'] == {'topic': '/clock', 'publisher': 'motor_sim', 'published': 3000,
                              'subscriber': 'recorder', 'received': 2952, 'lost': 48}
    # Status on wall-time timers is listed, never counted as lost (some goes out before the recorder subscribed).
    assert rows['/diagnostics']['publisher'] == 'controller+motor_sim' and rows['/diagnostics']['lost'] is None
    assert summary['lost_total'] == 48 and not succeeded(summary)
    assert '/clock' in text and 'lost messages: 48' in text


def test_a_complete_bag_passes():
    summary, _ = _recorded_run({'/clock': 3000, '/motor/encoder': 3000, '/diagnostics': 5})
    assert summary['lost_total'] == 0 and succeeded(summary)
