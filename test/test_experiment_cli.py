"""rukf-experiment: option checking (one-line errors, non-zero exit), a short run's files, and a tiny
paper run end to end (report with table, claims and figures)."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from rukf_ros.experiment.cli import SENSITIVITY_SCALES, main, paper_configs
from rukf_ros.experiment.closed_loop import run_label
from rukf_ros.experiment.traces import COLUMNS


@pytest.mark.parametrize('argv,needle', [
    (['run', '--duration', '-1'], '--duration'),
    (['run', '--duration', 'nan'], '--duration'),
    (['run', '--estimator', 'ekf'], '--estimator'),
    (['run', '--horizon', '0'], '--horizon'),
    (['run', '--omega-s', '0'], '--omega-s'),
    (['run', '--seed', '-3'], '--seed'),
    (['paper', '--seeds', '0'], '--seeds'),
    (['run', '--iterations', '0'], '--iterations'),
    (['run', '--alpha-noise-scale', '-2'], '--alpha-noise-scale'),
    (['paper', '--estimators', 'ukf,kalman'], '--estimators'),
    (['paper', '--sensitivity-seeds', '-1'], '--sensitivity-seeds'),
    (['fly'], 'invalid choice'),
    ([], 'required'),
])
def test_bad_options_exit_nonzero_with_one_line(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code != 0
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and needle in err, err


def test_console_script_bad_option_subprocess():
    proc = subprocess.run([sys.executable, '-m', 'rukf_ros.experiment.cli', 'run', '--horizon', '0'],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip().count('\n') == 0 and 'horizon' in proc.stderr


def test_run_writes_trace_and_summary(tmp_path, capsys):
    assert main(['run', '--estimator', 'ukf', '--duration', '0.5', '--seed', '4', '--output', str(tmp_path),
                 '--no-progress']) == 0
    npz = tmp_path / 'ukf_ws2.4_seed4.npz'
    columns = dict(np.load(npz))                      # the one-line load the docs promise
    assert set(columns) == set(COLUMNS) and all(v.shape == (500,) for v in columns.values())
    meta = json.loads((tmp_path / 'ukf_ws2.4_seed4.json').read_text())
    assert meta['config']['seed'] == 4 and meta['config']['estimator']['estimator'] == 'ukf'
    assert meta['summary']['rms_tracking'] == pytest.approx(
        np.sqrt(np.mean((columns['theta_ref'] - columns['theta']) ** 2)))
    assert 'ukf_ws2.4_seed4' in capsys.readouterr().out


def test_tiny_paper_run_writes_report(tmp_path):
    out, report = tmp_path / 'runs', tmp_path / 'report'
    env = dict(os.environ, MPLBACKEND='Agg')
    proc = subprocess.run([sys.executable, '-m', 'rukf_ros.experiment.cli', 'paper', '--seeds', '2',
                           '--duration', '1', '--horizon', '2', '--jobs', '2', '--output', str(out),
                           '--report-dir', str(report), '--no-progress'],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr
    text = (report / 'report.md').read_text()
    for needle in ('UKF, unbiased', 'paper RUKF (h = 2), biased', 'iterated RUKF (h = 2, M = 2), unbiased',
                   '1. paper RUKF (h = 2), unbiased basis', '3. iterated RUKF (h = 2, M = 2), biased basis',
                   'Paired ratios against the UKF', 'seed 1', 'fig_main_tracking.png'):
        assert needle in text
    assert len(list(out.glob('*.npz'))) == 12
    pngs = list(report.glob('*.png'))
    assert len(pngs) >= 6 and all(p.stat().st_size > 1000 for p in pngs)
    # `report` rebuilds from the saved runs.
    assert main(['report', '--output', str(out), '--report-dir', str(tmp_path / 'again')]) == 0
    assert (tmp_path / 'again' / 'report.md').exists()
    # ... also without the index an interrupted `paper` never writes: from the runs' own JSON files.
    (out / 'paper_runs.json').unlink()
    assert main(['report', '--output', str(out), '--report-dir', str(tmp_path / 'third')]) == 0
    assert 'paper RUKF (h = 2), biased' in (tmp_path / 'third' / 'report.md').read_text()
    assert main(['report', '--output', str(tmp_path / 'empty'), '--report-dir', str(tmp_path / 'x')]) == 2


def test_paper_grid_is_seed_major_with_sensitivity_runs_of_their_own_labels():
    configs = paper_configs(3, 10.0, 4, ('ukf', 'irukf'), iterations=3, sensitivity_seeds=2)
    assert len(configs) == 3 * 2 * 2 + len(SENSITIVITY_SCALES) * 2 * 2 * 2
    labels = [run_label(c) for c in configs]
    assert len(set(labels)) == len(labels)
    assert labels[:4] == ['ukf_ws2.4_seed0', 'irukf_h4_M3_ws2.4_seed0', 'ukf_ws0.01_seed0', 'irukf_h4_M3_ws0.01_seed0']
    assert 'irukf_h4_M3_ws2.4_qa10_seed1' in labels and 'ukf_ws0.01_qa0.1_seed0' in labels
    scaled = [c for c in configs if run_label(c) == 'ukf_ws2.4_qa10_seed0'][0]
    assert scaled.estimator.alpha_noise_density == pytest.approx((1e-3, 1e-3, 1e-5))


@pytest.mark.parametrize('command', [['omega-s', '--report-only'], ['report']])
def test_an_unreadable_notes_file_is_one_line_and_status_2(tmp_path, capsys, command):
    missing = tmp_path / 'no_such_notes.md'
    runs = tmp_path / 'runs'
    runs.mkdir()
    if command[0] == 'report':
        # report reads the notes after finding runs: give it one (a saved summary of a short run)
        assert main(['run', '--duration', '0.05', '--output', str(runs), '--no-progress']) == 0
    code = main([*command, '--output', str(runs), '--report-dir', str(tmp_path), '--notes', str(missing)])
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert code == 2
    assert err[-1].startswith('rukf-experiment: error: --notes: ') and 'no_such_notes.md' in err[-1]
