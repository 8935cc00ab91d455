"""Reports that cannot go stale silently: a report states the commit of its runs and each run's command with its
numbers; rerunning one run's command reproduces them, and a report that no longer stands for the code carries a
stale line in its header (the committed report included)."""
import json
import shlex
from pathlib import Path

import numpy as np
import pytest

from rukf_ros.experiment.cli import build_parser, main, make_config, paper_configs, run_command, simulate_and_save
from rukf_ros.experiment.omega_s_study import study_configs
from rukf_ros.experiment.provenance import STALE_MARKER, staleness
from rukf_ros.experiment.report import mark_report, recorded_runs, report_status, write_report

COMMITTED_REPORT = Path(__file__).resolve().parents[1] / 'docs' / 'paper_report' / 'report.md'


def _config_of(command: str):
    """The configuration a ``rukf-experiment run`` line simulates (parsed as the CLI parses it)."""
    args = build_parser().parse_args(shlex.split(command)[1:])
    return make_config(args.estimator, args.horizon, args.omega_s, args.duration, args.seed,
                       compensation=not args.no_compensation, iterations=args.iterations,
                       alpha_noise_scale=args.alpha_noise_scale, estimate_omega_s=args.estimate_omega_s,
                       constrain_alpha=args.constrain_alpha, backend=args.backend)


def test_the_run_command_redoes_the_configuration():
    configs = paper_configs(1, 60.0, 4, sensitivity_seeds=1) + study_configs(1, 30.0, ('ukf', 'irukf'), ('irukf',))
    configs.append(make_config('rukf', 8, 0.01, 12.5, seed=3, compensation=False))
    for config in configs:
        command = run_command(config)
        assert command is not None and _config_of(command) == config, command
    assert run_command(configs[0].replace(disturbance_std=0.01)) is None     # not a CLI configuration


def _header(text: str) -> str:
    return text.split('\n## ', 1)[0]


def _rerun_mismatches(row: dict, folder: Path, seconds=None) -> list:
    """Rerun a report row's command (for ``seconds``: its check numbers; else the whole run) and list the numbers
    that differ from the report's (compared to the 10 digits it prints)."""
    words = shlex.split(row['command'])[1:]
    if seconds is not None:
        words[words.index('--duration') + 1] = repr(float(seconds))
    assert main(words + ['--output', str(folder), '--no-progress']) == 0
    record = json.loads((folder / f"{row['label'] if seconds is None else _label(words)}.json").read_text())
    if seconds is None:
        got = {'rms_tracking': record['summary']['rms_tracking'],
               'rms_tracking_low_velocity': record['summary']['rms_tracking_low_velocity']}
    else:
        check = record['check']
        assert check['seconds'] == row['check_seconds']
        got = {'check_rms_tracking': check['rms_tracking'], 'check_theta_hat': check['estimate'][0],
               'check_alpha1_hat': check['estimate'][3]}
    return [(k, row[k], v) for k, v in got.items() if not float(f'{v:.10g}') == row[k]]


def _label(words) -> str:
    from rukf_ros.experiment.closed_loop import run_label
    return run_label(_config_of('rukf-experiment ' + ' '.join(shlex.quote(w) for w in words)))


@pytest.fixture(scope='module')
def small_report(tmp_path_factory):
    """A report of two 6 s UKF runs (seed 2, both bases), written as `paper` writes one."""
    root = tmp_path_factory.mktemp('report')
    records = [simulate_and_save(make_config('ukf', 4, omega_s, 6.0, seed=2), root / 'runs', decimate=1)
               for omega_s in (2.4, 0.01)]
    path = write_report(records, root / 'report')
    return root, records, path.read_text()


def test_a_report_states_commit_command_and_per_run_numbers(small_report):
    _, records, text = small_report
    header = _header(text)
    commit = records[0]['provenance']['commit']
    assert records[0]['provenance'] == records[1]['provenance']
    assert f'`{commit[:12]}' in header and records[0]['command'] in header
    # The stale line is there exactly when the runs do not stand for the code here (e.g. a dirty checkout).
    reason = staleness([r['provenance'] for r in records])
    assert (STALE_MARKER in header) == (reason is not None)
    assert report_status(text) == reason
    rows = recorded_runs(text)
    assert [r['label'] for r in rows] == [r['label'] for r in records]
    assert rows[1]['rms_tracking'] == pytest.approx(records[1]['summary']['rms_tracking'], rel=1e-9)


def test_rerunning_one_cell_reproduces_the_report(small_report, tmp_path):
    _, _, text = small_report
    row = recorded_runs(text)[1]                       # the UKF, biased basis, seed 2
    assert row['check_seconds'] == 5.0
    assert _rerun_mismatches(row, tmp_path / 'whole') == []
    assert _rerun_mismatches(row, tmp_path / 'start', seconds=row['check_seconds']) == []
    # ... and the comparison would notice a report whose numbers are not the code's.
    edited = dict(row, rms_tracking=row['rms_tracking'] * (1 + 1e-6), check_alpha1_hat=row['check_alpha1_hat'] + 1e-6)
    assert [m[0] for m in _rerun_mismatches(edited, tmp_path / 'edited')] == ['rms_tracking']
    assert [m[0] for m in _rerun_mismatches(edited, tmp_path / 'edited', seconds=5.0)] == ['check_alpha1_hat']


def test_committed_report_reproduces_or_says_it_is_stale(tmp_path):
    text = COMMITTED_REPORT.read_text()
    header = _header(text)
    rows = [r for r in recorded_runs(text) if r['command'] and ' --estimator ukf ' in r['command']]
    if not rows:
        # A report from before reports recorded their runs: nothing to rerun, so it must say it is stale.
        assert report_status(text) is not None
        assert STALE_MARKER in header, 'the report cannot be checked: mark it (rukf-experiment report-status --mark)'
        return
    mismatches = _rerun_mismatches(rows[0], tmp_path, seconds=rows[0]['check_seconds'])
    assert not mismatches or STALE_MARKER in header, (
        f'{COMMITTED_REPORT.name} no longer reproduces ({mismatches}): regenerate it, or mark it stale '
        '(rukf-experiment report-status --mark)')


def test_report_status_marks_and_unmarks_the_header(tmp_path, capsys):
    report = tmp_path / 'report.md'
    original = '# Title\n\nGenerated by hand.\n\n## Results\n'
    report.write_text(original)
    assert main(['report-status', str(report)]) == 1
    assert report.read_text() == original                      # without --mark nothing is written
    assert main(['report-status', str(report), '--mark']) == 1
    marked = report.read_text()
    assert marked.split('\n')[2].startswith(STALE_MARKER) and 'states no commit' in marked
    assert mark_report(marked, 'another reason').count(STALE_MARKER) == 1
    assert mark_report(marked, None) == original
    assert 'stale: the report states no commit' in capsys.readouterr().out
    assert main(['report-status', str(tmp_path / 'missing.md')]) == 2
    assert 'missing.md' in capsys.readouterr().err


def test_staleness_rules():
    assert staleness([]) == 'no runs'
    assert 'do not record' in staleness([{'commit': 'unknown', 'dirty': False}])
    assert 'uncommitted' in staleness([{'commit': 'a' * 40, 'dirty': True}])
    assert 'different commits' in staleness([{'commit': 'a' * 40, 'dirty': False}, {'commit': 'b' * 40,
                                                                                  'dirty': False}])
    assert 'cannot compare' in staleness([{'commit': 'f' * 40, 'dirty': False}])      # no such commit
    assert np.isnan(recorded_runs('# r\n\n## Runs\n\n| `x` | n/a | 1 | 2 | n/a | 3 | 4 | 5 |\n')[0]['check_seconds'])
