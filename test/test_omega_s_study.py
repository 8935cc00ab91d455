"""The omega_s study (`rukf-experiment omega-s`): its grid, the convergence-time metric against hand-made series,
a tiny study end to end (runs saved, report written from them, reused by a second call without new runs)."""
import math

import numpy as np
import pytest

from rukf_ros.experiment.cli import main
from rukf_ros.experiment.closed_loop import run_label
from rukf_ros.experiment.omega_s_report import band_times
from rukf_ros.experiment.omega_s_study import VARIANTS, study_configs, variant_of
from rukf_ros.experiment.report import recorded_runs


def test_band_times_against_hand_made_series():
    t = np.arange(10.0)
    assert band_times(t, np.full(10, 2.4), 2.4) == (0.0, 0.0)
    x = np.array([0.01, 1.0, 2.3, 2.9, 2.5, 2.45, 2.4, 2.4, 2.41, 2.39])   # in at 2, out at 3, in from 4
    assert band_times(t, x, 2.4) == (2.0, 4.0)
    first, settled = band_times(t, np.append(x[:-1], 3.0), 2.4)           # leaves the band at the end
    assert first == 2.0 and math.isnan(settled)
    assert all(math.isnan(v) for v in band_times(t, np.full(10, 0.01), 2.4))
    assert band_times(t, np.full(10, 2.63), 2.4) == (0.0, 0.0)            # just inside 10 %
    assert math.isnan(band_times(t, np.full(10, 2.65), 2.4)[0])


def test_the_grid_pairs_every_variant_by_seed():
    configs = study_configs(2, 1.0, estimators=('ukf', 'irukf'), constrained=('irukf',))
    labels = [run_label(c) for c in configs]
    assert len(labels) == len(set(labels)) == 2 * 3 * 2 + 2 * 1 * 1
    names = {variant_of(c.estimator.__dict__).name for c in configs}
    assert names == {v.name for v in VARIANTS}
    # the unconstrained variants of all seeds come first (an interrupted study keeps whole comparisons)
    first_constrained = next(i for i, c in enumerate(configs) if c.estimator.constrain_alpha)
    assert not any(c.estimator.constrain_alpha for c in configs[:first_constrained])
    assert all(c.estimator.constrain_alpha for c in configs[first_constrained:])
    with pytest.raises(ValueError, match='not a run of the omega_s study'):
        variant_of({'omega_s': 1.0, 'estimate_omega_s': False})


def test_a_tiny_study_end_to_end(tmp_path, capsys):
    runs, report = tmp_path / 'runs', tmp_path / 'report'
    argv = ['omega-s', '--seeds', '1', '--duration', '0.4', '--estimators', 'ukf', '--constrained', 'ukf',
            '--jobs', '1', '--output', str(runs), '--report-dir', str(report), '--no-progress']
    assert main(argv) == 0
    saved = sorted(p.name for p in runs.glob('*.npz'))
    assert saved == sorted(f'{label}.npz' for label in ('ukf_ws0.01_est_seed0', 'ukf_ws2.4_seed0', 'ukf_ws0.01_seed0',
                                                        'ukf_ws2.4_con_seed0'))
    text = (report / 'omega_s.md').read_text()
    for heading in ('## How the estimate converges', '## Tracking: ω_s estimated against the fixed bases',
                    '## Constraints: what `constrain_alpha` changes', '### The covariance after a projection'):
        assert heading in text
    assert '| UKF | estimated |' in text and '| UKF | unbiased |' in text and '| UKF | 0 |' in text
    assert (report / 'fig_omega_s.png').stat().st_size > 0
    # Its provenance: the commit in the header, every run's command and numbers at the end.
    rows = recorded_runs(text)
    assert len(rows) == 4 and all(r['command'].startswith('rukf-experiment run ') for r in rows)
    assert 'Code: runs made at commit' in text.split('## Set-up')[0]
    # A second call reuses the saved runs: nothing is simulated again.
    mtimes = {p: p.stat().st_mtime_ns for p in runs.glob('*.npz')}
    capsys.readouterr()
    assert main(argv) == 0
    assert {p: p.stat().st_mtime_ns for p in runs.glob('*.npz')} == mtimes
    assert 'running' not in capsys.readouterr().err


def test_report_only_without_runs_is_a_clear_error(tmp_path, capsys):
    assert main(['omega-s', '--report-only', '--output', str(tmp_path / 'none'),
                 '--report-dir', str(tmp_path / 'r')]) == 2
    assert 'no runs of the study' in capsys.readouterr().err
