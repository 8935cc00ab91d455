"""The paper report: table over seeds, the paper's claims checked against the numbers, PNG figures.

Input: the run records that ``rukf-experiment paper`` collects (one per configuration and seed: settings,
summary metrics, wall time, path of the saved, decimated trace). Output: ``report.md`` plus figures in
the report folder. Verdicts are computed from the numbers with the rules stated in the report itself.
"""
import datetime
import math
import os
import platform
from collections import OrderedDict
from pathlib import Path

import numpy as np

from rukf_ros.experiment.traces import Trace

FIGURE_DPI = 80
PLOT_SAMPLE = 0.01               # s between plotted samples (the traces are 1 kHz)
UNBIASED = 2.4
BIASED = 0.01
# Verdict thresholds (stated in the report).
PERIODIC_REPEATABILITY = 0.5     # RMS(period-to-period change) / in-period std below this: periodic
SETTLING_PAPER = 70.0            # s
SETTLING_FACTOR = 2.0            # "about 70 s": within a factor 2


def _group_key(record):
    est = record['config']['estimator']
    name = f"RUKF (h = {est['horizon']})" if est['estimator'] == 'rukf' else 'UKF'
    return est['omega_s'], est['estimator'], name


def group_records(records):
    """OrderedDict (omega_s, estimator, display name) -> records sorted by seed; unbiased UKF first."""
    groups = {}
    for record in records:
        groups.setdefault(_group_key(record), []).append(record)
    order = sorted(groups, key=lambda k: (-k[0], k[1] != 'ukf'))
    return OrderedDict((k, sorted(groups[k], key=lambda r: r['config']['seed'])) for k in order)


def _values(records, metric, index=None, source='summary'):
    out = []
    for r in records:
        v = r[source][metric] if source else r[metric]
        out.append(v[index] if index is not None else v)
    return np.asarray(out, dtype=float)


def _mean_spread(values):
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return math.nan, math.nan
    spread = float(np.std(values, ddof=1)) if values.size > 1 else 0.0
    return float(np.mean(values)), spread


def _fmt(values, scale=1.0, digits=3):
    mean, spread = _mean_spread(np.asarray(values) * scale)
    if not math.isfinite(mean):
        return 'n/a'
    return f'{mean:.{digits}g} ± {spread:.2g}'


def _paired(ukf, rukf, metric, index=None):
    """Per-seed ratio RUKF / UKF of a metric over the seeds both have; (mean ratio, wins, n)."""
    by_seed_u = {r['config']['seed']: r for r in ukf}
    pairs = [(by_seed_u[r['config']['seed']], r) for r in rukf if r['config']['seed'] in by_seed_u]
    ratios, wins = [], 0
    for u, r in pairs:
        vu = u['summary'][metric] if index is None else u['summary'][metric][index]
        vr = r['summary'][metric] if index is None else r['summary'][metric][index]
        if vu > 0 and math.isfinite(vu) and math.isfinite(vr):
            ratios.append(vr / vu)
            wins += vr < vu
    return (float(np.mean(ratios)) if ratios else math.nan), wins, len(ratios)


def _percent(ratio):
    return f'{abs(1 - ratio) * 100:.1f} % {"lower" if ratio < 1 else "higher"}'


# ---- table --------------------------------------------------------------------------------------------
def results_table(groups) -> str:
    head = ('| configuration | RMS tracking (mrad) | RMS tracking, low velocity (mrad) | '
            'low velocity, t ≥ 50 s (mrad) | '
            'RMS err. α̂0 (mN m) | RMS err. α̂1 (mN m) | RMS err. α̂2 (mN m s/rad) | '
            'std α̂0 last 50 s (mN m) | std α̂1 last 50 s (mN m) | std α̂2 last 50 s (mN m s/rad) | '
            'RMS err. F̂f (mN m) | wall time (s) | × real time |')
    lines = [head, '|' + '---|' * (head.count('|') - 1)]
    for (omega_s, _, name), recs in groups.items():
        label = f'{name}, {"unbiased" if omega_s == UNBIASED else "biased"} (ω_s = {omega_s:g})'
        alpha_err = [_fmt(_values(recs, 'alpha_rms_error', i), 1e3) for i in range(3)]
        if omega_s != UNBIASED:
            alpha_err = [f'({v})' for v in alpha_err]   # no true value exists for a biased basis
        cells = [label, _fmt(_values(recs, 'rms_tracking'), 1e3), _fmt(_values(recs, 'rms_tracking_low_velocity'), 1e3),
                 _fmt(_values(recs, 'rms_tracking_low_velocity_after_burn_in'), 1e3),
                 *alpha_err, *[_fmt(_values(recs, 'alpha_std_last_period', i), 1e3) for i in range(3)],
                 _fmt(_values(recs, 'friction_rms_error'), 1e3),
                 _fmt(_values(recs, 'wall_time', source=None)), _fmt(_values(recs, 'real_time_factor', source=None))]
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines)


# ---- claims -------------------------------------------------------------------------------------------
def _find(groups, omega_s, estimator):
    for (ws, est, name), recs in groups.items():
        if est == estimator and abs(ws - omega_s) < 1e-12:
            return name, recs
    return None, []


def claims(groups) -> list:
    """[(title, verdict, explanation)] for the paper's three claims."""
    out = []
    _, ukf_u = _find(groups, UNBIASED, 'ukf')
    rname, rukf_u = _find(groups, UNBIASED, 'rukf')
    _, ukf_b = _find(groups, BIASED, 'ukf')
    _, rukf_b = _find(groups, BIASED, 'rukf')

    if ukf_u and rukf_u:
        r_all, w_all, n = _paired(ukf_u, rukf_u, 'rms_tracking')
        r_low, w_low, _ = _paired(ukf_u, rukf_u, 'rms_tracking_low_velocity')
        r_late, w_late, _ = _paired(ukf_u, rukf_u, 'rms_tracking_low_velocity_after_burn_in')
        better = r_all < 1 and r_low < 1
        most_low = r_low < r_all
        verdict = ('held' if better and most_low else 'partly held' if (r_all < 1 or r_low < 1)
                   else 'did not hold')
        out.append((
            '1. Unbiased basis: RUKF tracks better than UKF, most of all at low velocity', verdict,
            f'{rname} / UKF RMS tracking error, paired by seed: whole run {r_all:.3f} ({_percent(r_all)}; '
            f'RUKF better in {w_all} of {n} seeds), low-velocity stretches {r_low:.3f} ({_percent(r_low)}; '
            f'{w_low} of {n}); low-velocity stretches after the first 50 s {r_late:.3f} ({_percent(r_late)}; '
            f'{w_late} of {n}). The difference is {"larger" if most_low else "not larger"} at low velocity.'))
        stds = [_paired(ukf_u, rukf_u, 'alpha_std_last_period', i) for i in range(3)]
        errs = [_paired(ukf_u, rukf_u, 'alpha_rms_error', i) for i in range(3)]
        smaller = sum(s[0] < 1 for s in stds)
        verdict = 'held' if smaller == 3 else 'partly held' if smaller else 'did not hold'
        out.append((
            '2. Unbiased basis: RUKF parameter estimates are less sensitive (smaller spread) than UKF',
            verdict,
            'RUKF / UKF standard deviation of α̂ over the last 50 s, paired by seed: '
            + ', '.join(f'α̂{i} {s[0]:.3f} (RUKF smaller in {s[1]} of {s[2]})' for i, s in enumerate(stds))
            + '; RMS error after burn-in: '
            + ', '.join(f'α̂{i} {e[0]:.3f}' for i, e in enumerate(errs)) + '.'))
    if ukf_b and rukf_b:
        parts, periodic_ok = [], True
        for label, recs in (('UKF', ukf_b), (rname or 'RUKF', rukf_b)):
            rep0 = _mean_spread(_values(recs, 'alpha_period_repeatability', 0))[0]
            rep2 = _mean_spread(_values(recs, 'alpha_period_repeatability', 2))[0]
            settle = _mean_spread(_values(recs, 'alpha_settling_time', 1))
            periodic_ok &= rep0 < PERIODIC_REPEATABILITY and rep2 < PERIODIC_REPEATABILITY
            parts.append(f'{label}: period-to-period change / in-period spread α̂0 {rep0:.2f}, α̂2 {rep2:.2f}; '
                         f'α̂1 settles after {settle[0]:.0f} ± {settle[1]:.0f} s')
        settle_all = np.concatenate([_values(ukf_b, 'alpha_settling_time', 1),
                                     _values(rukf_b, 'alpha_settling_time', 1)])
        settle_mean = float(np.nanmean(settle_all)) if np.any(np.isfinite(settle_all)) else math.nan
        settle_ok = (math.isfinite(settle_mean)
                     and SETTLING_PAPER / SETTLING_FACTOR <= settle_mean <= SETTLING_PAPER * SETTLING_FACTOR)
        r_all, w_all, n = _paired(ukf_b, rukf_b, 'rms_tracking')
        track_ok = r_all < 1
        held = sum((periodic_ok, settle_ok, track_ok))
        verdict = 'held' if held == 3 else 'partly held' if held else 'did not hold'
        out.append((
            '3. Biased basis (ω_s = 0.01): α̂0, α̂2 periodic over 50 s, α̂1 settles after about 70 s, '
            'RUKF tracks slightly better', verdict,
            '; '.join(parts) + f'. Periodic pattern: {"yes" if periodic_ok else "no"} (rule: ratio < '
            f'{PERIODIC_REPEATABILITY}); settling near 70 s: {"yes" if settle_ok else "no"} (rule: within a '
            f'factor {SETTLING_FACTOR:g}); RUKF / UKF RMS tracking error {r_all:.3f} ({_percent(r_all)}; '
            f'RUKF better in {w_all} of {n} seeds).'))
    return out


# ---- discussion ---------------------------------------------------------------------------------------
def discussion(groups) -> list:
    """Markdown lines: sample-to-sample jitter of the estimates per configuration, and what it means."""
    lines = ['| configuration | jitter α̂0 (mN m) | jitter α̂1 (mN m) | jitter α̂2 (mN m s/rad) |', '|---|---|---|---|']
    for (omega_s, _, name), recs in groups.items():
        if not all('alpha_jitter_last_period' in r['summary'] for r in recs):
            continue
        cells = [_fmt(_values(recs, 'alpha_jitter_last_period', i), 1e3) for i in range(3)]
        lines.append(f'| {name}, ω_s = {omega_s:g} | ' + ' | '.join(cells) + ' |')
    if len(lines) == 2:
        return []
    return [
        'Jitter is the RMS change of α̂ from one sample to the next over the last 50 s:',
        '',
        *lines,
        '',
        'Why the RUKF can jitter where the UKF does not: as the RUKF is built here, each window starts from '
        'the filtered estimate the filter published h samples earlier. The estimates at k, k + h, k + 2h, … '
        'therefore form one recursion, and the h residues of k modulo h are h filters that share every '
        'measurement but not their priors. Where the measurements determine the state the h branches agree '
        '(for a linear-Gaussian model each of them is exactly the Kalman filter); in a direction the data do '
        'not determine they keep whatever they had, and the published estimate alternates between the '
        'branches from sample to sample. With the biased basis exp(−(ω/0.01)²) vanishes for |ω| above a few '
        'hundredths of a rad/s, so α1 is unobservable almost everywhere and is the parameter to watch here.',
        '',
    ]


# ---- figures ------------------------------------------------------------------------------------------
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


def write_figures(groups, folder: Path) -> dict:
    """Figures in the spirit of the paper's Figs. 3-9, from the first seed of each configuration."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    traces = {}
    for (ws, est, name), recs in groups.items():
        tr = _load_first(recs)
        if tr is not None:
            step = max(1, int(round(PLOT_SAMPLE / float(tr['t'][1] - tr['t'][0])))) if len(tr) > 1 else 1
            traces[(ws, est)] = (name, tr.decimated(step), recs[0])
    figures = {}
    colours = {'ukf': 'tab:red', 'rukf': 'tab:blue'}

    def save(fig, key, caption):
        path = folder / f'{key}.png'
        fig.savefig(path, dpi=FIGURE_DPI)
        plt.close(fig)
        figures[key] = (path.name, caption)

    any_trace = next(iter(traces.values()), None)
    if any_trace is None:
        return figures
    true_alpha = any_trace[2]['config']['true_alpha']

    # Fig. 3: reference.
    _, tr, _ = any_trace
    fig, ax = plt.subplots(2, 1, figsize=(9, 4.2), sharex=False)
    ax[0].plot(tr['t'], tr['theta_ref'], lw=0.3, color='k')
    ax[0].set_ylabel('θ_r (rad)')
    ax[0].set_title('Reference θ_r = 2.8 sin(0.02πt) sin(2πt)')
    zoom = (tr['t'] >= 20) & (tr['t'] <= 30)
    ax[1].plot(tr['t'][zoom], tr['theta_ref'][zoom], lw=0.8, color='k', label='θ_r')
    ax[1].plot(tr['t'][zoom], tr['omega_ref'][zoom] / 10, lw=0.8, color='tab:green', label='ω_r / 10')
    ax[1].set_xlabel('t (s)')
    ax[1].legend(loc='upper right', fontsize=8)
    fig.tight_layout()
    save(fig, 'fig3_reference', 'Reference (paper Fig. 3); below, 10 s of angle and velocity.')

    # Figs. 4 and 9: tracking error envelopes.
    for ws, key, title in ((UNBIASED, 'fig4_tracking_unbiased', 'unbiased basis, ω_s = 2.4'),
                           (BIASED, 'fig9_tracking_biased', 'biased basis, ω_s = 0.01')):
        have = [(est, traces[(ws, est)]) for est in ('ukf', 'rukf') if (ws, est) in traces]
        if not have:
            continue
        fig, axes = plt.subplots(len(have), 1, figsize=(9, 2.2 * len(have) + 0.6), sharex=True, sharey=True)
        axes = np.atleast_1d(axes)
        for ax, (est, (name, tr, rec)) in zip(axes, have):
            tc, emax = _envelope(tr['t'], tr['theta_ref'] - tr['theta'])
            ax.semilogy(tc, np.maximum(emax, 1e-6), lw=0.8, color=colours[est])
            ax.set_ylabel('max |θ_r − θ| (rad)')
            ax.set_title(f'{name}: tracking error per 0.5 s (seed {rec["config"]["seed"]}), {title}', fontsize=9)
            ax.grid(True, which='both', alpha=0.3)
        axes[-1].set_xlabel('t (s)')
        fig.tight_layout()
        save(fig, key, f'Tracking error, {title} (paper Fig. {4 if ws == UNBIASED else 9}): max |error| per 0.5 s.')

    # Fig. 5: parameter estimates against truth (unbiased).
    have = [(est, traces[(UNBIASED, est)]) for est in ('ukf', 'rukf') if (UNBIASED, est) in traces]
    if have:
        fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
        for i in range(3):
            for est, (name, tr, _) in have:
                axes[i].plot(tr['t'], tr[f'alpha{i}_hat'], lw=0.6, color=colours[est], label=name)
            axes[i].axhline(true_alpha[i], color='k', ls='--', lw=0.8, label='truth')
            lo, hi = 0.5 * true_alpha[i], 1.5 * true_alpha[i]
            axes[i].set_ylim(lo, hi)
            axes[i].set_ylabel(f'α̂{i}')
        axes[0].legend(loc='upper right', fontsize=8, ncol=3)
        axes[0].set_title('Friction parameter estimates, unbiased basis (truth dashed)', fontsize=9)
        axes[-1].set_xlabel('t (s)')
        fig.tight_layout()
        save(fig, 'fig5_parameters_unbiased', 'Parameter estimates against truth, unbiased basis (paper Fig. 5); '
             'y-range ±50 % of the true value.')

    # Figs. 6 and 7: biased parameters.
    have = [(est, traces[(BIASED, est)]) for est in ('ukf', 'rukf') if (BIASED, est) in traces]
    if have:
        fig, axes = plt.subplots(3, 1, figsize=(9, 6.5))
        for est, (name, tr, _) in have:
            t = tr['t']
            last = t > t[-1] - 50.0
            axes[0].plot(t[last], tr['alpha0_hat'][last], lw=0.7, color=colours[est], label=name)
            axes[1].plot(t[last], tr['alpha2_hat'][last], lw=0.7, color=colours[est], label=name)
            axes[2].plot(t, tr['alpha1_hat'], lw=0.7, color=colours[est], label=name)
        axes[0].set_ylabel('α̂0 (last 50 s)')
        axes[1].set_ylabel('α̂2 (last 50 s)')
        axes[2].set_ylabel('α̂1 (whole run)')
        axes[2].set_xlabel('t (s)')
        axes[0].legend(loc='upper right', fontsize=8)
        axes[0].set_title('Biased basis (ω_s = 0.01): parameter estimates', fontsize=9)
        fig.tight_layout()
        save(fig, 'fig6_7_parameters_biased', 'Biased basis: α̂0, α̂2 over the last envelope period '
             '(paper Fig. 6) and α̂1 over the whole run (paper Fig. 7).')

    # Fig. 8: friction torque estimate against truth.
    rows = [(ws, est) for ws in (UNBIASED, BIASED) for est in ('ukf', 'rukf') if (ws, est) in traces]
    if rows:
        fig, axes = plt.subplots(len(rows), 1, figsize=(9, 1.9 * len(rows) + 0.6), sharex=True, sharey=True)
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
        save(fig, 'fig8_friction', 'Friction torque: true (black) and estimated (red) over 2 s late in the run '
             '(paper Fig. 8; plotted at 100 Hz).')

    # Main figure: rolling tracking error, both bases, both filters.
    if traces:
        fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True, sharey=True)
        for ax, ws in zip(axes, (UNBIASED, BIASED)):
            for est in ('ukf', 'rukf'):
                if (ws, est) not in traces:
                    continue
                name, tr, _ = traces[(ws, est)]
                e = tr['theta_ref'] - tr['theta']
                per = max(1, int(round(1.0 / (tr['t'][1] - tr['t'][0]))))
                n = len(e) // per * per
                rms = np.sqrt((e[:n] ** 2).reshape(-1, per).mean(axis=1))
                ax.semilogy(tr['t'][:n].reshape(-1, per).mean(axis=1), rms, lw=0.9, color=colours[est], label=name)
            ax.set_title(f'RMS tracking error per second, {"unbiased" if ws == UNBIASED else "biased"} basis '
                         f'(ω_s = {ws:g})', fontsize=9)
            ax.set_ylabel('rad')
            ax.grid(True, which='both', alpha=0.3)
            ax.legend(loc='upper right', fontsize=8)
        axes[-1].set_xlabel('t (s)')
        fig.tight_layout()
        save(fig, 'fig_main_tracking',
             'UKF vs RUKF: RMS tracking error per second, unbiased (top) and biased (bottom).')
    return figures


# ---- report -------------------------------------------------------------------------------------------
def _settings_section(record) -> str:
    c = record['config']
    e, g = c['estimator'], c['gains']
    resolution = 2 * math.pi / c['counts_per_rev']
    R = e['measurement_variance']
    if R is None:
        R = (2 * math.pi / e['counts_per_rev']) ** 2 / 12
    return '\n'.join([
        f"- Plant (the project's own numbers; the paper's reference [16] values are not available): "
        f"J = {c['J']} kg m², "
        f"α = {c['true_alpha']} (N m, N m, N m s/rad), ω_s = {c['true_omega_s']} rad/s; Filippov integration "
        f"with a {c['plant_substep'] * 1e3:g} ms internal step, zero-order-hold torque.",
        f"- Encoder {c['counts_per_rev']} counts/rev (resolution {resolution:.3e} rad), sample time "
        f"{c['dt'] * 1e3:g} ms, {c['duration']:g} s per run.",
        f"- Randomness (the seed): a white torque disturbance of std {c['disturbance_std']} N m held over each "
        "sample, and the offset of the encoder's count grid (uniform within one count). Same seed, same trace.",
        f"- Estimator (identical for UKF and RUKF; only the filter and ω_s change): state [θ, ω, α0, α1, α2], "
        f"measurement the encoder angle, R = {R:.3e} rad² (quantisation variance); Q(dt) from spectral "
        f"densities q_θ = {e['angle_noise_density']:g} rad²/s, q_ω = {e['velocity_noise_density']:g} rad²/s³, "
        f"q_α = {e['alpha_noise_density']} per second; initial α̂ = {e['initial_alpha']} (half the truth), "
        f"initial std {e['initial_std']}; Merwe sigma points α = {e['sigma_alpha']:g}, β = {e['sigma_beta']:g}, "
        f"κ = {e['sigma_kappa']:g}; process model: Filippov Euler step, at most {e['max_substep'] * 1e3:g} ms.",
        f"- Controller: u = J α_r + kp (θ_r − θ̂) + kd (ω_r − ω̂) + F_f(ω̂; α̂, ω_s of the estimator), "
        f"kp = {g['kp']:g} N m/rad, kd = {g['kd']:g} N m s/rad (ω_n = {math.sqrt(g['kp'] / c['J']):.0f} rad/s, "
        f"ζ = {g['kd'] / (2 * math.sqrt(g['kp'] * c['J'])):.2f}), |u| ≤ {g['torque_limit']:g} N m, compensation "
        f"velocity: {g['compensation_velocity']}.",
    ])


def write_report(records, folder, elapsed=None, jobs=None) -> Path:
    """Write ``report.md`` and its figures into ``folder``; returns the report path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if not records:
        raise ValueError('no run records to report on')
    groups = group_records(records)
    figures = write_figures(groups, folder)
    seeds = sorted({r['config']['seed'] for r in records})
    first = records[0]
    lines = [
        '# Paper Section 4, reproduced offline: UKF versus RUKF for adaptive friction compensation',
        '',
        f'Generated by `rukf-experiment paper --seeds {len(seeds)} --duration {first["config"]["duration"]:g}` '
        f'on {datetime.date.today().isoformat()} ({platform.machine()}, {os.cpu_count()} cores'
        + (f', {jobs} parallel runs' if jobs else '') + (f', {elapsed / 60:.1f} min in all' if elapsed else '')
        + f'). Seeds {seeds}; every number is mean ± standard deviation over the seeds.',
        '',
        '## Set-up',
        '',
        _settings_section(first),
        '',
        '## Results',
        '',
        results_table(groups),
        '',
        'Definitions: tracking error θ_r − θ with the *true* angle; low-velocity stretches are the samples '
        'where |sin(0.02πt)| < 0.2 (±3.2 s around t = 0, 50, 100, … s); α̂ errors are RMS over t ≥ 50 s '
        '(bracketed for the biased basis, whose α has no true value to match); "std last 50 s" is the standard '
        'deviation of α̂ over the last envelope half-period; F̂_f error is F_f(ω̂; α̂) minus the friction torque '
        'the plant applies (including static friction while stuck), RMS over t ≥ 50 s; wall time is the '
        'simulation loop of one run (one core each, two runs in parallel, on a 2-core machine shared with other '
        'jobs, so these are upper bounds; `python -m benchmarks.run closed_loop` measures the loop alone).',
        '',
        '## The paper\'s claims',
        '',
    ]
    for title, verdict, text in claims(groups):
        lines += [f'**{title}: {verdict}.** {text}', '']
    lines += [
        'Rules: a claim "held" when the paired (same seed) mean ratio RUKF/UKF is on the claimed side of 1 for '
        'every part of it, "partly held" when some parts are. A ratio within the seed-to-seed spread is a '
        'small effect even when it is on the claimed side; see the counts of seeds.',
        '',
        '## Discussion',
        '',
        *discussion(groups),
        '## Figures',
        '',
    ]
    for key, (name, caption) in figures.items():
        lines += [f'![{key}]({name})', '', f'*{caption}*', '']
    path = folder / 'report.md'
    path.write_text('\n'.join(lines) + '\n')
    return path
