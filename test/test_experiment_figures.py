"""The paper report's figures (rukf_ros.experiment.figures) from synthetic traces: which figures are drawn
for which configurations present, in which order, with which captions, and which trace each one uses."""
import numpy as np
import pytest

from rukf_ros.experiment.figures import write_figures
from rukf_ros.experiment.grouping import BIASED, UNBIASED, GroupKey
from rukf_ros.experiment.traces import Trace

ALL = ['fig3_reference', 'fig4_tracking_unbiased', 'fig5_parameters_unbiased', 'fig6_7_parameters_biased',
       'fig8_friction', 'fig9_tracking_biased', 'fig_main_tracking']


def _trace(tmp_path, label, seconds=3.0, offset=0.0):
    t = np.arange(0.0, seconds, 1e-3)
    theta_ref = 2.8 * np.sin(0.02 * np.pi * t) * np.sin(2 * np.pi * t)
    columns = {'t': t, 'theta_ref': theta_ref, 'omega_ref': np.gradient(theta_ref, t),
               'theta': theta_ref + 1e-3 * np.sin(7 * t) + offset,
               'friction_true': 0.3 * np.tanh(t), 'friction_hat': 0.29 * np.tanh(t)}
    for i, a in enumerate((0.3, 0.2, 0.02)):
        columns[f'alpha{i}_hat'] = a * (1 + 0.1 * np.cos(t + i))
    return str(Trace(columns).save(tmp_path / label))


def _group(tmp_path, estimator, omega_s, name, scale=1.0, seeds=(0, 1), missing_first=False):
    records = []
    for seed in seeds:
        path = _trace(tmp_path, f'{name}_{omega_s}_{scale}_{seed}'.replace(' ', '_'), offset=seed)
        if missing_first and seed == seeds[0]:
            path = str(tmp_path / 'no_such_trace.npz')
        records.append({'trace': path, 'config': {'seed': seed, 'true_alpha': [0.3, 0.2, 0.02]}})
    return GroupKey(scale, omega_s, estimator, name), records


def test_every_figure_for_both_bases_in_order_with_captions(tmp_path):
    groups = dict([_group(tmp_path, 'ukf', UNBIASED, 'UKF'), _group(tmp_path, 'irukf', UNBIASED, 'iterated'),
                   _group(tmp_path, 'ukf', BIASED, 'UKF'), _group(tmp_path, 'rukf', BIASED, 'paper')])
    figures = write_figures(groups, tmp_path)
    assert sorted(figures) == ALL
    assert list(figures)[0] == 'fig3_reference' and list(figures)[-1] == 'fig_main_tracking'
    for key, (name, caption) in figures.items():
        assert name == f'{key}.png' and (tmp_path / name).read_bytes()[:4] == b'\x89PNG' and caption.endswith('.')
    assert 'paper Fig. 9' in figures['fig9_tracking_biased'][1]
    assert 'paper Fig. 4' in figures['fig4_tracking_unbiased'][1]


def test_only_the_unbiased_figures_without_a_biased_run(tmp_path):
    groups = dict([_group(tmp_path, 'ukf', UNBIASED, 'UKF'),
                   _group(tmp_path, 'ukf', UNBIASED, 'UKF scaled', scale=10.0)])   # sensitivity: not drawn
    figures = write_figures(groups, tmp_path)
    assert list(figures) == ['fig3_reference', 'fig4_tracking_unbiased', 'fig5_parameters_unbiased',
                             'fig8_friction', 'fig_main_tracking']


def test_the_first_readable_seed_of_the_first_configuration_is_drawn(tmp_path, monkeypatch):
    drawn = []
    original = Trace.decimated

    def spy(self, every):
        drawn.append((float(self['theta'][0] - self['theta_ref'][0]), every))
        return original(self, every)

    monkeypatch.setattr(Trace, 'decimated', spy)
    groups = dict([_group(tmp_path, 'irukf', UNBIASED, 'h2', seeds=(3, 4), missing_first=True),
                   _group(tmp_path, 'irukf', UNBIASED, 'h4', seeds=(0,))])      # same kind: skipped
    figures = write_figures(groups, tmp_path)
    assert drawn == [(pytest.approx(4.0), 10)]       # seed 4 (seed 3's file is missing), thinned to 100 Hz
    assert 'fig_main_tracking' in figures


def test_no_trace_no_figure(tmp_path):
    key, records = _group(tmp_path, 'ukf', UNBIASED, 'UKF', seeds=(0,), missing_first=True)
    assert write_figures({key: records}, tmp_path / 'none') == {}
