"""Figures of the paper report in the spirit of the paper's Figs. 3-9, from the first seed of each
configuration (default noise tuning): reference, tracking error, parameter estimates, friction torque."""
import os
from pathlib import Path

import numpy as np

from .grouping import BIASED, ESTIMATOR_ORDER, UNBIASED
from .traces import Trace

FIGURE_DPI = 80
PLOT_SAMPLE = 0.01               # s between plotted samples (the traces are 1 kHz)


def _load_first(recs):
    for r in recs:
        path = r.get('trace')
        if path and os.path.exists(path):
            return Trace.load(path)
    return None


def _envelope(t, x, bin_seconds=0.5):
    """Max |x| per bin: a compact picture of an oscillating error. Returns (bin centres, max)."""
    if len(t) < 2:
        return t, np.abs(x)
    per = max(1, int(round(bin_seconds / (t[1] - t[0]))))
    n = len(t) // per * per
    return t[:n].reshape(-1, per).mean(axis=1), np.abs(x[:n]).reshape(-1, per).max(axis=1)


COLOURS = {'ukf': 'tab:red', 'rukf': 'tab:blue', 'irukf': 'tab:green'}


def write_figures(groups, folder: Path) -> dict:
    """Figures in the spirit of the paper's Figs. 3-9, from the first seed of each configuration.
    Returns ``{figure key: (file name, caption)}`` in the order they were drawn."""
    traces = _first_traces(groups)
    out = _FigureFolder(folder)
    if not traces:
        return out.figures
    kinds = [k for k in ESTIMATOR_ORDER if any(est == k for _, est in traces)]
    any_trace = next(iter(traces.values()))
    true_alpha = any_trace[2]['config']['true_alpha']
    _reference_figure(out, any_trace[1])
    _tracking_envelopes(out, traces, kinds)
    _unbiased_parameters(out, traces, kinds, true_alpha)
    _biased_parameters(out, traces, kinds)
    _friction_torque(out, traces, kinds)
    _main_tracking(out, traces, kinds)
    return out.figures


def _first_traces(groups) -> dict:
    """``{(omega_s, estimator): (name, trace thinned to PLOT_SAMPLE, record)}``: the unscaled configurations,
    one per filter kind and basis (the first, e.g. the smallest h, M), from their first readable seed."""
    traces = {}
    for key, recs in groups.items():
        if abs(key.alpha_scale - 1.0) > 1e-9:
            continue
        ws, est, name = key.omega_s, key.estimator, key.name
        if (ws, est) in traces:
            continue
        tr = _load_first(recs)
        if tr is not None:
            step = max(1, int(round(PLOT_SAMPLE / float(tr['t'][1] - tr['t'][0])))) if len(tr) > 1 else 1
            traces[(ws, est)] = (name, tr.decimated(step), recs[0])
    return traces


class _FigureFolder:
    """Where the figures go: saves each as ``<key>.png`` and keeps its caption."""

    def __init__(self, folder: Path):
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        self.plt = plt
        self.folder = folder
        self.figures = {}

    def save(self, fig, key, caption):
        path = self.folder / f'{key}.png'
        fig.savefig(path, dpi=FIGURE_DPI)
        self.plt.close(fig)
        self.figures[key] = (path.name, caption)


def _present(traces, kinds, ws):
    return [(est, traces[(ws, est)]) for est in kinds if (ws, est) in traces]


def _reference_figure(out: _FigureFolder, tr):
    """Fig. 3: the reference, whole run and 10 s of angle and velocity."""
    fig, ax = out.plt.subplots(2, 1, figsize=(9, 4.2), sharex=False)
    ax[0].plot(tr['t'], tr['theta_ref'], lw=0.3, color='k')
    ax[0].set_ylabel('θ_r (rad)')
    ax[0].set_title('Reference θ_r = 2.8 sin(0.02πt) sin(2πt)')
    zoom = (tr['t'] >= 20) & (tr['t'] <= 30)
    ax[1].plot(tr['t'][zoom], tr['theta_ref'][zoom], lw=0.8, color='k', label='θ_r')
    ax[1].plot(tr['t'][zoom], tr['omega_ref'][zoom] / 10, lw=0.8, color='tab:green', label='ω_r / 10')
    ax[1].set_xlabel('t (s)')
    ax[1].legend(loc='upper right', fontsize=8)
    fig.tight_layout()
    out.save(fig, 'fig3_reference', 'Reference (paper Fig. 3); below, 10 s of angle and velocity.')


def _tracking_envelopes(out: _FigureFolder, traces, kinds):
    """Figs. 4 and 9: the tracking error's envelope per filter, one figure per basis."""
    for ws, key, title in ((UNBIASED, 'fig4_tracking_unbiased', 'unbiased basis, ω_s = 2.4'),
                           (BIASED, 'fig9_tracking_biased', 'biased basis, ω_s = 0.01')):
        have = _present(traces, kinds, ws)
        if not have:
            continue
        fig, axes = out.plt.subplots(len(have), 1, figsize=(9, 2.2 * len(have) + 0.6), sharex=True, sharey=True)
        axes = np.atleast_1d(axes)
        for ax, (est, (name, tr, rec)) in zip(axes, have):
            tc, emax = _envelope(tr['t'], tr['theta_ref'] - tr['theta'])
            ax.semilogy(tc, np.maximum(emax, 1e-6), lw=0.8, color=COLOURS[est])
            ax.set_ylabel('max |θ_r − θ| (rad)')
            ax.set_title(f'{name}: tracking error per 0.5 s (seed {rec["config"]["seed"]}), {title}', fontsize=9)
            ax.grid(True, which='both', alpha=0.3)
        axes[-1].set_xlabel('t (s)')
        fig.tight_layout()
        out.save(fig, key, f'Tracking error, {title} (paper Fig. {4 if ws == UNBIASED else 9}): max |error| per 0.5 s.')


def _unbiased_parameters(out: _FigureFolder, traces, kinds, true_alpha):
    """Fig. 5: the parameter estimates against the truth, unbiased basis."""
    have = _present(traces, kinds, UNBIASED)
    if not have:
        return
    fig, axes = out.plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    for i in range(3):
        for est, (name, tr, _) in have:
            axes[i].plot(tr['t'], tr[f'alpha{i}_hat'], lw=0.6, color=COLOURS[est], label=name)
        axes[i].axhline(true_alpha[i], color='k', ls='--', lw=0.8, label='truth')
        lo, hi = 0.5 * true_alpha[i], 1.5 * true_alpha[i]
        axes[i].set_ylim(lo, hi)
        axes[i].set_ylabel(f'α̂{i}')
    axes[0].legend(loc='upper right', fontsize=8, ncol=3)
    axes[0].set_title('Friction parameter estimates, unbiased basis (truth dashed)', fontsize=9)
    axes[-1].set_xlabel('t (s)')
    fig.tight_layout()
    out.save(fig, 'fig5_parameters_unbiased', 'Parameter estimates against truth, unbiased basis (paper Fig. 5); '
             'y-range ±50 % of the true value.')


def _biased_parameters(out: _FigureFolder, traces, kinds):
    """Figs. 6 and 7: the biased basis' parameter estimates."""
    have = _present(traces, kinds, BIASED)
    if not have:
        return
    fig, axes = out.plt.subplots(3, 1, figsize=(9, 6.5))
    for est, (name, tr, _) in have:
        t = tr['t']
        last = t > t[-1] - 50.0
        axes[0].plot(t[last], tr['alpha0_hat'][last], lw=0.7, color=COLOURS[est], label=name)
        axes[1].plot(t[last], tr['alpha2_hat'][last], lw=0.7, color=COLOURS[est], label=name)
        axes[2].plot(t, tr['alpha1_hat'], lw=0.7, color=COLOURS[est], label=name)
    axes[0].set_ylabel('α̂0 (last 50 s)')
    axes[1].set_ylabel('α̂2 (last 50 s)')
    axes[2].set_ylabel('α̂1 (whole run)')
    axes[2].set_xlabel('t (s)')
    axes[0].legend(loc='upper right', fontsize=8)
    axes[0].set_title('Biased basis (ω_s = 0.01): parameter estimates', fontsize=9)
    fig.tight_layout()
    out.save(fig, 'fig6_7_parameters_biased', 'Biased basis: α̂0, α̂2 over the last envelope period '
             '(paper Fig. 6) and α̂1 over the whole run (paper Fig. 7).')


def _friction_torque(out: _FigureFolder, traces, kinds):
    """Fig. 8: the friction torque estimate against the truth, 2 s late in the run, every configuration."""
    rows = [(ws, est) for ws in (UNBIASED, BIASED) for est in kinds if (ws, est) in traces]
    if not rows:
        return
    fig, axes = out.plt.subplots(len(rows), 1, figsize=(9, 1.9 * len(rows) + 0.6), sharex=True, sharey=True)
    axes = np.atleast_1d(axes)
    for ax, key in zip(axes, rows):
        name, tr, _ = traces[key]
        t = tr['t']
        window = (t >= t[-1] - 25.5) & (t <= t[-1] - 23.5)    # 2 s around an envelope maximum
        ax.plot(t[window], tr['friction_true'][window], color='k', lw=1.0, label='true')
        ax.plot(t[window], tr['friction_hat'][window], color='tab:red', lw=0.8, label='estimate')
        ax.set_title(f'{name}, ω_s = {key[0]:g}', fontsize=9)
        ax.set_ylabel('F_f (N m)')
    axes[0].legend(loc='upper right', fontsize=8)
    axes[-1].set_xlabel('t (s)')
    fig.tight_layout()
    out.save(fig, 'fig8_friction', 'Friction torque: true (black) and estimated (red) over 2 s late in the run '
             '(paper Fig. 8; plotted at 100 Hz).')


def _rms_per_second(tr):
    """(second centres, RMS tracking error of each whole second)."""
    e = tr['theta_ref'] - tr['theta']
    per = max(1, int(round(1.0 / (tr['t'][1] - tr['t'][0]))))
    n = len(e) // per * per
    return tr['t'][:n].reshape(-1, per).mean(axis=1), np.sqrt((e[:n] ** 2).reshape(-1, per).mean(axis=1))


def _main_tracking(out: _FigureFolder, traces, kinds):
    """The main figure: RMS tracking error per second, both bases, every filter."""
    fig, axes = out.plt.subplots(2, 1, figsize=(9, 5), sharex=True, sharey=True)
    for ax, ws in zip(axes, (UNBIASED, BIASED)):
        for est, (name, tr, _) in _present(traces, kinds, ws):
            centres, rms = _rms_per_second(tr)
            ax.semilogy(centres, rms, lw=0.9, color=COLOURS[est], label=name)
        ax.set_title(f'RMS tracking error per second, {"unbiased" if ws == UNBIASED else "biased"} basis '
                     f'(ω_s = {ws:g})', fontsize=9)
        ax.set_ylabel('rad')
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
    axes[-1].set_xlabel('t (s)')
    fig.tight_layout()
    out.save(fig, 'fig_main_tracking',
             'UKF, paper RUKF and iterated RUKF: RMS tracking error per second, unbiased (top) and biased (bottom).')
