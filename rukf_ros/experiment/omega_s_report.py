"""The report of the omega_s study (:mod:`rukf_ros.experiment.omega_s_study`): ``omega_s.md`` and its figures.

Sections: how the estimated omega_s converges (time to within 10 % of the truth, what it ends at), tracking and
alpha errors of the estimated-omega_s runs against the fixed unbiased and biased ones (paired by seed), what
``constrain_alpha`` changes, and the projection's covariance treatment measured where the posterior is exact
(:mod:`rukf_ros.experiment.projection_consistency`).
"""
import datetime
import math
import os
import platform
from pathlib import Path

import numpy as np

from .grouping import ESTIMATOR_ORDER, display_name
from .grouping import UNBIASED as TRUE_OMEGA_S
from .omega_s_study import variant_of
from .provenance import stale_banner, staleness
from .report import RUNS_HEADING, RUNS_INTRO, provenance_lines, runs_table, versions_of
from .statistics import fmt, paired_ratio, values
from .traces import Trace

BAND = 0.10                  # "within 10 %" of the truth
BURN_IN = 50.0               # s; as in the paper report's metrics
FIGURE_DPI = 80


def band_times(t: np.ndarray, x: np.ndarray, truth: float, band: float = BAND):
    """``(first, settled)``: the first time ``x`` is within ``band`` (relative) of ``truth``, and the time from
    which it stays within to the end of the run; NaN for never. ``t``, ``x`` shape (N,)."""
    inside = np.abs(np.asarray(x) / truth - 1.0) <= band
    if not inside.any():
        return math.nan, math.nan
    first = float(t[int(np.argmax(inside))])
    if not inside[-1]:
        return first, math.nan
    outside = np.flatnonzero(~inside)
    settled = float(t[0]) if outside.size == 0 else float(t[outside[-1] + 1])
    return first, settled


def _by(records):
    """``{(estimator, variant name): [records]}`` and the estimators present, in the report's order."""
    table = {}
    for r in records:
        est = r['config']['estimator']
        table.setdefault((est['estimator'], variant_of(est).name), []).append(r)
    kinds = [k for k in ESTIMATOR_ORDER if any(k == e for e, _ in table)]
    return table, kinds


def _name(record) -> str:
    return display_name(record['config']['estimator'])


def _load(record):
    path = record.get('trace')
    return Trace.load(path) if path and os.path.exists(path) else None


def _omega_s_facts(records):
    """Per run of the estimated variant: first / settled time within 10 %, the final estimate (mean of the
    last 10 s)."""
    facts = []
    for r in records:
        tr = _load(r)
        if tr is None:
            continue
        t, w = tr['t'], tr['omega_s_hat']
        first, settled = band_times(t, w, TRUE_OMEGA_S)
        late = t >= min(BURN_IN, t[-1] / 2)
        deviation = np.abs(w[late] / TRUE_OMEGA_S - 1.0)
        facts.append((r['config']['seed'], first, settled, float(np.mean(w[t >= t[-1] - 10.0])),
                      float(np.mean(deviation <= BAND)), float(deviation.max())))
    return facts


def _times(x):
    x = np.asarray(x, dtype=float)
    reached = x[np.isfinite(x)]
    if reached.size == 0:
        return f'never (0 of {x.size})'
    return f'{fmt(reached, digits=3)} s ({reached.size} of {x.size})'


def _convergence_table(table, kinds) -> str:
    rows = ['| filter | ω̂_s at the end (last 10 s) | first within 10 % | within 10 % from then on | '
            'time within 10 % after 50 s | largest deviation after 50 s |', '|---|---|---|---|---|---|']
    for kind in kinds:
        for variant in ('estimated',):
            recs = table.get((kind, variant))
            if not recs:
                continue
            facts = _omega_s_facts(recs)
            if not facts:
                continue
            label = _name(recs[0]) + (', α constrained' if 'constrained' in variant else '')
            final = [f[3] for f in facts]
            rows.append(f'| {label} | {fmt(final, digits=4)} rad/s | {_times([f[1] for f in facts])} | '
                        f'{_times([f[2] for f in facts])} | {fmt([100 * f[4] for f in facts])} % | '
                        f'{fmt([100 * f[5] for f in facts])} % |')
    return '\n'.join(rows)


def _per_seed_convergence(table, kinds) -> str:
    rows = ['| filter | seed | ω̂_s final | first within 10 % (s) | settled (s) | within 10 % after 50 s |',
            '|---|---|---|---|---|---|']
    for kind in kinds:
        recs = table.get((kind, 'estimated'), [])
        for seed, first, settled, final, inside, _ in sorted(_omega_s_facts(recs)):
            rows.append(f'| {_name(recs[0])} | {seed} | {final:.4g} | {first:.1f} | {settled:.1f} | '
                        f'{100 * inside:.1f} % |'.replace('| nan |', '| never |'))
    return '\n'.join(rows)


def _ratio_cell(base, other, name) -> str:
    if not base:
        return 'n/a'
    ratio = paired_ratio(base, other, name)
    return f'{ratio.text()} ({ratio.wins}/{ratio.n} better)'


def _tracking_table(table, kinds) -> str:
    rows = ['| filter | RMS tracking (mrad): ω_s estimated | unbiased (2.4 held) | biased (0.01 held) | '
            'estimated / unbiased | estimated / biased | low velocity: estimated / unbiased |',
            '|---|---|---|---|---|---|---|']
    for kind in kinds:
        est, unb, bia = (table.get((kind, v), []) for v in ('estimated', 'unbiased', 'biased'))
        if not est:
            continue
        cells = [fmt(values(recs, 'rms_tracking'), 1e3) if recs else 'n/a' for recs in (est, unb, bia)]
        ratios = [_ratio_cell(base, est, name) for base, name in ((unb, 'rms_tracking'), (bia, 'rms_tracking'),
                                                                  (unb, 'rms_tracking_low_velocity'))]
        rows.append(f'| {_name(est[0])} | ' + ' | '.join(cells + ratios) + ' |')
    return '\n'.join(rows)


def _alpha_table(table, kinds) -> str:
    rows = ['| filter | variant | α̂ RMS error after 50 s: α0 (mN m) | α1 (mN m) | α2 (mN m s/rad) | '
            'final error (last 1 s): α0 | α1 | α2 |', '|---|---|---|---|---|---|---|---|']
    for kind in kinds:
        for variant in ('estimated', 'unbiased', 'biased', 'unbiased, constrained'):
            recs = table.get((kind, variant))
            if not recs:
                continue
            rms = [fmt(values(recs, 'alpha_rms_error', i), 1e3) for i in range(3)]
            final = [fmt(values(recs, 'alpha_final_error', i), 1e3) for i in range(3)]
            shown = [f'[{c}]' for c in rms + final] if variant == 'biased' else rms + final
            rows.append(f'| {_name(recs[0])} | {variant} | ' + ' | '.join(shown) + ' |')
    return '\n'.join(rows)


def _negative_alpha(record):
    """(fraction of samples with some alpha_hat < 0, the smallest alpha_hat component) of one run."""
    tr = _load(record)
    if tr is None:
        return math.nan, math.nan
    alpha = tr.alpha_hat
    return float(np.mean((alpha < 0).any(axis=1))), float(alpha.min())


def _normalised_alpha_error(record, burn_in=50.0):
    """Mean of ((alpha_hat_i - alpha_i) / alpha_std_i)^2 over i and the samples after the burn-in: 1 for a
    filter whose alpha std is right, below 1 when it is conservative."""
    tr = _load(record)
    if tr is None:
        return math.nan
    after = tr['t'] >= min(burn_in, tr['t'][-1] / 2)
    truth = np.asarray(record['config']['true_alpha'], dtype=float)
    std = np.stack([tr[f'alpha{i}_std'] for i in range(3)], axis=1)[after]
    return float(np.mean(((tr.alpha_hat[after] - truth) / std) ** 2))


def _constraint_table(table, kinds) -> str:
    rows = ['| filter | variant | samples with some α̂ < 0: free | constrained | smallest α̂ (mN m): free | '
            'constrained | tracking constrained / free | α̂ RMS error constrained / free (α0, α1, α2) | '
            'normalised α̂ error², free → constrained |', '|---|---|---|---|---|---|---|---|---|']
    for kind in kinds:
        for variant in ('unbiased',):
            free, con = table.get((kind, variant), []), table.get((kind, variant + ', constrained'), [])
            if not (free and con):
                continue
            seeds = {r['config']['seed'] for r in con}
            free = [r for r in free if r['config']['seed'] in seeds]
            neg_free = [_negative_alpha(r) for r in free]
            neg_con = [_negative_alpha(r) for r in con]
            track = paired_ratio(free, con, 'rms_tracking').text()
            alpha = ', '.join(f'{paired_ratio(free, con, "alpha_rms_error", i).mean:.3f}' for i in range(3))
            nees = (fmt([_normalised_alpha_error(r) for r in free]) + ' → '
                    + fmt([_normalised_alpha_error(r) for r in con]))
            rows.append(f'| {_name(free[0])} | {variant} | {fmt([n[0] * 100 for n in neg_free])} % | '
                        f'{fmt([n[0] * 100 for n in neg_con])} % | {fmt([n[1] * 1e3 for n in neg_free])} | '
                        f'{fmt([n[1] * 1e3 for n in neg_con])} | {track} | {alpha} | {nees} |')
    return '\n'.join(rows)


def _figures(table, kinds, folder: Path) -> list:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    figures = []
    estimated = [(k, table[(k, 'estimated')]) for k in kinds if (k, 'estimated') in table]
    if estimated:
        fig, axes = plt.subplots(len(estimated), 1, figsize=(9, 2.4 * len(estimated)), sharex=True, squeeze=False)
        for ax, (_kind, recs) in zip(axes[:, 0], estimated):
            for r in sorted(recs, key=lambda r: r['config']['seed']):
                tr = _load(r)
                if tr is not None:
                    ax.plot(tr['t'], tr['omega_s_hat'], lw=0.8, label=f"seed {r['config']['seed']}")
            ax.axhspan(TRUE_OMEGA_S * (1 - BAND), TRUE_OMEGA_S * (1 + BAND), color='0.85', zorder=0)
            ax.axhline(TRUE_OMEGA_S, color='k', lw=0.8, ls='--')
            ax.set_ylabel('ω̂_s (rad/s)')
            ax.set_ylim(0.0, 2.0 * TRUE_OMEGA_S)
            ax.set_title(f'{_name(recs[0])}: ω_s estimated from 0.01 (grey: within 10 % of 2.4)', fontsize=9)
        axes[0, 0].legend(fontsize=7, ncol=5, loc='lower right')
        axes[-1, 0].set_xlabel('t (s)')
        fig.tight_layout()
        fig.savefig(folder / 'fig_omega_s.png', dpi=FIGURE_DPI)
        plt.close(fig)
        figures.append(('fig_omega_s.png', 'The estimated Stribeck velocity over time, every seed (axis clipped at '
                                           '4.8 rad/s).'))
    default = next((k for k in ('irukf', 'ukf', 'rukf') if k in kinds), None)
    runs = {v: next((r for r in sorted(table.get((default, v), []), key=lambda r: r['config']['seed'])), None)
            for v in ('estimated', 'unbiased', 'biased')}
    if default and all(runs.values()):
        fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
        colours = {'estimated': 'tab:green', 'unbiased': 'tab:blue', 'biased': 'tab:red'}
        for variant, r in runs.items():
            tr = _load(r)
            if tr is None:
                continue
            for i, ax in enumerate(axes):
                ax.plot(tr['t'], tr[f'alpha{i}_hat'], lw=0.8, color=colours[variant], label=variant)
        for i, ax in enumerate(axes):
            ax.axhline(runs['unbiased']['config']['true_alpha'][i], color='k', lw=0.8, ls='--')
            ax.set_ylabel(f'α̂{i}')
        axes[0].legend(fontsize=7, ncol=3)
        axes[0].set_title(f'{_name(runs["unbiased"])}, seed {runs["unbiased"]["config"]["seed"]}: friction '
                          'parameters with ω_s estimated, held at the truth, held at 0.01 (dashed: truth)', fontsize=9)
        axes[-1].set_xlabel('t (s)')
        fig.tight_layout()
        fig.savefig(folder / 'fig_omega_s_alpha.png', dpi=FIGURE_DPI)
        plt.close(fig)
        figures.append(('fig_omega_s_alpha.png', 'α̂ of the default filter, first seed: ω_s estimated against the '
                        'two fixed bases.'))
    return figures


def write_omega_s_report(records, folder, elapsed=None, jobs=None, notes=None, consistency=None) -> Path:
    """Write ``omega_s.md`` and its figures into ``folder``; ``notes`` (markdown) goes first; ``consistency``
    a :class:`~rukf_ros.experiment.projection_consistency.ConsistencyResult` (measured here when None)."""
    from .projection_consistency import measure
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if not records:
        raise ValueError('no runs of the omega_s study to report on')
    table, kinds = _by(records)
    seeds = sorted({r['config']['seed'] for r in records})
    durations = sorted({r['config']['duration'] for r in records})
    consistency = consistency or measure()
    lines = [
        '# Beyond the paper: the Stribeck velocity estimated online, friction parameters kept non-negative', '',
        f'Generated by `rukf-experiment omega-s` on {datetime.date.today().isoformat()} ({platform.machine()}, '
        f'{os.cpu_count()} cores' + (f', {jobs} parallel runs' if jobs else '')
        + (f', {elapsed / 60:.1f} min in all' if elapsed else '')
        + f'). {len(records)} closed-loop runs of {", ".join(f"{d:g}" for d in durations)} s, seeds {seeds}; the '
        'set-up of the [paper report](report.md) (plant ω_s = 2.4 rad/s); entries are mean ± standard deviation '
        'over seeds, ratios paired by seed (mean [95 % t interval]).', '',
        *provenance_lines(records), '',
    ]
    reason = staleness(versions_of(records))
    if reason is not None:
        lines[1:1] = ['', stale_banner(reason)]
    if notes:
        lines += [notes.strip(), '']
    lines += [
        '## Set-up', '',
        '- *estimated*: `estimate_omega_s` (the state gets log ω_s), starting from the biased 0.01 rad/s with the '
        'default prior std of log ω_s, 2.75 (the truth is 2 std away), random walk 1e-3 /s, bounds '
        '[1e-3, 100] rad/s, the alphas kept ≥ 0 (always so with ω_s estimated) and a bound challenged after 10 s '
        '(`omega_s_escape_trial`); *unbiased* / *biased*: ω_s held at 2.4 / 0.01, the paper\'s two bases. '
        '*constrained*: the unbiased basis with `constrain_alpha` (α0, α1, α2 ≥ 0). All other settings are the '
        'defaults.',
        '', '## How the estimate converges', '', _convergence_table(table, kinds), '',
        '"Within 10 %": |ω̂_s / 2.4 − 1| ≤ 0.1 (traces sampled every 10 ms); "from then on": to the end of the run.',
        '', _per_seed_convergence(table, kinds), '',
        '## Tracking: ω_s estimated against the fixed bases', '', _tracking_table(table, kinds), '',
        '## Friction parameters', '', _alpha_table(table, kinds), '',
        'Bracketed: the biased basis, whose α has no true value to match.', '',
        '## Constraints: what `constrain_alpha` changes', '', _constraint_table(table, kinds), '',
        '"Normalised α̂ error²": the mean over components and samples after 50 s of ((α̂_i − α_i) / σ_i)², σ_i the '
        "filter's posterior std: 1 when the std is right, below 1 when it is conservative.", '',
        '### The covariance after a projection', '',
        'The projection moves the mean and leaves the covariance as it is. Measured on a linear-Gaussian problem '
        f'whose posterior is exact (d = {consistency.d} non-negative parameters, prior mean 0.3 prior std from the '
        f'bound, two measurements, {consistency.trials} trials; a bound active in '
        f'{100 * consistency.active_fraction:.1f} % of them; `python -m '
        'rukf_ros.experiment.projection_consistency`):', '', consistency.table(), '',
        f'Over the trials with an active bound the projected mean\'s NEES is {consistency.nees_projected_active:.3f}. '
        'The truncated Gaussian (the exact posterior given the bound, by rejection sampling) is consistent; the '
        'projected mean is more accurate than the unconstrained one and, with the covariance left as is, '
        'conservative (NEES below d): the covariance overstates the error, it never understates it. Truncated '
        'moments would be sharper but have no closed form beyond one dimension; the filters keep the covariance.', '',
        '## Figures', '',
    ]
    for name, caption in _figures(table, kinds, folder):
        lines += [f'![{name}]({name})', '', f'*{caption}*', '']
    lines += [RUNS_HEADING, '', RUNS_INTRO, '', runs_table(records), '']
    path = folder / 'omega_s.md'
    path.write_text('\n'.join(lines) + '\n')
    return path
