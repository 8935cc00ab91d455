"""The paper report: assembles tables, claims, discussion and figures into ``report.md``.

Input: the run records that ``rukf-experiment paper`` collects (one per configuration and seed: settings,
summary metrics, wall time, path of the saved trace). The numbers come from ``tables`` and ``claims``
(statistics in ``statistics``, grouping in ``grouping``), the figures from ``figures``; this module only
writes the document. Verdicts are computed from the numbers with the rules stated in the report itself.

Provenance: the header states the commit the runs were made at (``uncommitted changes`` when the code was dirty)
and the per-run command; a table at the end lists every run's command with its numbers, among them its ``check``
numbers (the first seconds of the run, which a short rerun reproduces exactly). A report whose runs do not stand
for the code here carries a stale line (:data:`~rukf_ros.experiment.provenance.STALE_MARKER`) under its title;
:func:`report_status` and :func:`mark_report` check and rewrite that for a report already written.
"""
import datetime
import json
import math
import os
import platform
import re
from pathlib import Path

from .claims import claims
from .figures import write_figures
from .grouping import group_records
from .provenance import STALE_MARKER, code_version, describe, stale_banner, staleness
from .tables import jitter_table, paired_table, per_seed_table, results_table, sensitivity_table

WHY_THE_PAPER_RUKF_JITTERS = (
    'Why the paper\'s RUKF jitters where the UKF does not: each window starts from the filtered estimate the '
    'filter published h samples earlier, so the estimates at k, k + h, k + 2h, … form one recursion and the h '
    'residues of k modulo h are h filters that share every measurement but not their priors. Where the '
    'measurements determine the state the h branches agree (for a linear-Gaussian model each of them is exactly '
    'the Kalman filter); in a direction the data do not determine they keep whatever they had, and the published '
    'estimate alternates between the branches from sample to sample. With the biased basis exp(−(ω/0.01)²) '
    'vanishes for |ω| above a few hundredths of a rad/s, so α1 is unobservable almost everywhere and is the '
    'parameter to watch. The iterated RUKF runs one chain: its window prior is the previous arrival prior '
    'advanced by one Kalman step, and the window is used to relinearise the transitions and measurements at the '
    'smoothed estimates (M passes). Its published estimates are one recursion, like the UKF\'s.')

RULES = (
    'Rules: every comparison is the per-seed ratio filter / UKF (same seed: same disturbance and encoder grid), '
    'reported as its mean over seeds with the 95 % Student-t interval and the number of seeds in which the '
    'filter is better. A part of a claim is "yes" when the interval lies on the claimed side of 1, "within noise" '
    'when only the mean does, "no" otherwise; a claim "held" when every part is yes, "partly held" when some are, '
    '"not shown" when every part is within noise, "did not hold" otherwise. Parts that need runs longer than '
    '100 s (the periodic pattern and the settling time of claim 3) are "not judged" on shorter runs.')


def _settings_section(record) -> str:
    c = record['config']
    e, g = c['estimator'], c['gains']
    resolution = 2 * math.pi / c['counts_per_rev']
    R = e['measurement_variance']
    if R is None:
        R = (2 * math.pi / e['counts_per_rev']) ** 2 / 12
    return '\n'.join([
        f"- Plant (the paper's reference [16] values are not available): J = {c['J']} kg m², "
        f"α = {c['true_alpha']} (N m, N m, N m s/rad), ω_s = {c['true_omega_s']} rad/s; Filippov integration "
        f"with a {c['plant_substep'] * 1e3:g} ms internal step, zero-order-hold torque.",
        f"- Encoder {c['counts_per_rev']} counts/rev (resolution {resolution:.3e} rad), sample time "
        f"{c['dt'] * 1e3:g} ms, {c['duration']:g} s per run.",
        f"- Randomness (the seed): a white torque disturbance of std {c['disturbance_std']} N m held over each "
        "sample, and the offset of the encoder's count grid (uniform within one count). Same seed, same trace.",
        f"- Estimator (identical for all filters; only the filter and ω_s change): state [θ, ω, α0, α1, α2], "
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


BEYOND_THE_PAPER = (
    '## Beyond the paper: ω_s estimated online, α kept non-negative\n\n'
    'The Stribeck velocity estimated with the other parameters from the biased start 0.01 rad/s, against the two '
    'fixed bases, and the friction parameters constrained to be non-negative: its own report, '
    '[omega_s.md](omega_s.md) (`rukf-experiment omega-s`).')


PROVENANCE_TAG = 'rukf-experiment provenance'
_PROVENANCE = re.compile(r'<!-- ' + PROVENANCE_TAG + r' (\{.*?\}) -->')
RUNS_HEADING = '## Runs'
RUN_COLUMNS = ('run', 'command', 'RMS tracking (rad)', 'low velocity (rad)', 'check: first s',
               'check: RMS tracking (rad)', 'check: θ̂ (rad)', 'check: α̂1 (N m)')


RUNS_INTRO = ('Every run, with the command that redoes it (add `--output DIR`). A seed gives the same trace at every '
              'length, so the "check" columns (the RMS tracking error over the first seconds and the estimate at '
              'their end) are reproduced exactly by the command with `--duration` set to those seconds: '
              '`test/test_report_provenance.py` reruns one.')


def versions_of(records) -> list[dict]:
    """The distinct code versions of the runs (a run without one: commit unknown)."""
    seen = []
    for r in records:
        v = r.get('provenance') or {'commit': 'unknown', 'dirty': False}
        v = {'commit': v.get('commit') or 'unknown', 'dirty': bool(v.get('dirty'))}
        if v not in seen:
            seen.append(v)
    return seen


def provenance_lines(records) -> list:
    versions = versions_of(records)
    commands = [r.get('command') for r in records]
    example = next((c for c in commands if c), None)
    lines = [
        f"Code: runs made at commit {', '.join(f'`{describe(v)}`' for v in versions)}; report written at "
        f"`{describe(code_version())}`.",
        '',
        'Per run: ' + (f'`{example}` (this one for the first run; every run\'s own line is in [Runs](#runs) at the '
                       'end, with its numbers)' if example else 'the runs do not record their command') + '.',
        '',
        f'<!-- {PROVENANCE_TAG} {json.dumps({"versions": versions})} -->',
    ]
    return lines


def _number(x) -> str:
    return 'n/a' if x is None else f'{x:.10g}'


def runs_table(records) -> str:
    """Every run's label, command and numbers (10 significant digits)."""
    rows = ['| ' + ' | '.join(RUN_COLUMNS) + ' |', '|' + '---|' * len(RUN_COLUMNS)]
    for r in records:
        s, check = r['summary'], r.get('check') or {}
        estimate = check.get('estimate') or [None] * 5
        rows.append('| ' + ' | '.join([
            f"`{r['label']}`", f"`{r['command']}`" if r.get('command') else 'n/a', _number(s['rms_tracking']),
            _number(s['rms_tracking_low_velocity']), _number(check.get('seconds')), _number(check.get('rms_tracking')),
            _number(estimate[0]), _number(estimate[3])]) + ' |')
    return '\n'.join(rows)


def recorded_runs(text: str) -> list[dict]:
    """The rows of a report's runs table: ``{'label', 'command' (or None), 'rms_tracking',
    'rms_tracking_low_velocity', 'check_seconds', 'check_rms_tracking', 'check_theta_hat',
    'check_alpha1_hat'}`` (numbers as floats, nan for n/a); [] if the report has no such table."""
    if RUNS_HEADING + '\n' not in text:
        return []
    keys = ('rms_tracking', 'rms_tracking_low_velocity', 'check_seconds', 'check_rms_tracking', 'check_theta_hat',
            'check_alpha1_hat')
    out = []
    for line in text.split(RUNS_HEADING + '\n', 1)[1].splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) != len(RUN_COLUMNS) or not cells[0].startswith('`'):
            continue
        row = {'label': cells[0].strip('`'), 'command': cells[1].strip('`') if cells[1] != 'n/a' else None}
        row.update({k: (math.nan if v == 'n/a' else float(v)) for k, v in zip(keys, cells[2:])})
        out.append(row)
    return out


def report_status(text: str, root=None) -> str | None:
    """Why a written report does not stand for the code in this checkout, or None when it does (its runs were
    made at one clean commit and the code has not changed since: :func:`~rukf_ros.experiment.provenance.staleness`)."""
    found = _PROVENANCE.search(text)
    if found is None:
        return 'the report states no commit (it was written before reports recorded one)'
    try:
        versions = json.loads(found.group(1))['versions']
    except (ValueError, KeyError, TypeError):
        return 'the report\'s provenance line cannot be read'
    return staleness(versions, root)


def mark_report(text: str, reason: str | None) -> str:
    """``text`` with its stale line (under the title) replaced by one for ``reason``, or removed if None."""
    lines = [line for line in text.split('\n') if not line.startswith(STALE_MARKER)]
    while len(lines) > 2 and lines[1] == '' and lines[2] == '':
        del lines[1]
    if reason is not None:
        lines[1:1] = ['', stale_banner(reason)]
    return '\n'.join(lines)


def write_report(records, folder, elapsed=None, jobs=None, notes=None) -> Path:
    """Write ``report.md`` and its figures into ``folder``; ``notes`` (markdown text) goes first, as the
    scope and closing notes of this run. Returns the report path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if not records:
        raise ValueError('no run records to report on')
    groups = group_records(records)
    figures = write_figures(groups, folder)
    main = [r for k, recs in groups.items() if k.alpha_scale == 1.0 for r in recs]
    seeds = sorted({r['config']['seed'] for r in main})
    durations = sorted({r['config']['duration'] for r in records})
    first = main[0] if main else records[0]
    lines = [
        '# Paper Section 4, reproduced offline: UKF, the paper\'s RUKF and the iterated RUKF for adaptive '
        'friction compensation',
        '',
        f'Generated by `rukf-experiment` on {datetime.date.today().isoformat()} ({platform.machine()}, '
        f'{os.cpu_count()} cores' + (f', {jobs} parallel runs' if jobs else '')
        + (f', {elapsed / 60:.1f} min in all' if elapsed else '')
        + f'). {len(records)} runs of {", ".join(f"{d:g}" for d in durations)} s; seeds {seeds} with the default '
        'tuning; table entries are mean ± standard deviation over seeds, ratios are paired by seed.',
        '',
        *provenance_lines(records),
        '',
    ]
    reason = staleness(versions_of(records))
    if reason is not None:
        lines[1:1] = ['', stale_banner(reason)]
    if notes:
        lines += [notes.strip(), '']
    lines += [
        '## Set-up', '', _settings_section(first), '',
        '## Results', '', results_table(groups), '',
        'Definitions: tracking error θ_r − θ with the *true* angle; low-velocity stretches are the samples where '
        '|sin(0.02πt)| < 0.2 (±3.2 s around t = 0, 50, 100, … s); α̂ errors are RMS after the burn-in (50 s, or half '
        'the run if shorter; bracketed for the biased basis, whose α has no true value to match); "std" is the '
        'standard deviation of α̂ over the last 50 s; F̂_f error is F_f(ω̂; α̂) minus the friction torque the plant '
        'applies, RMS after the burn-in; × real time is the simulation loop of one run on a shared machine (an '
        'upper bound on the cost; `python -m benchmarks.run closed_loop` measures the loop alone).',
        '',
        '### Paired ratios against the UKF (mean [95 % interval] (seeds better / seeds))', '',
        paired_table(groups), '',
        '### Per-seed ratio of the RMS tracking error to the UKF\'s', '', per_seed_table(groups), '',
        '### Per-seed ratio of the low-velocity RMS tracking error to the UKF\'s', '',
        per_seed_table(groups, 'rms_tracking_low_velocity'), '',
        '## The paper\'s claims, per window filter', '',
    ]
    for title, verdict, text in claims(groups):
        lines += [f'**{title}: {verdict}.** {text}', '']
    lines += [RULES, '', '## Sample-to-sample jitter of the parameter estimates', '',
              'RMS change of α̂ from one sample to the next over the last 50 s:', '', jitter_table(groups), '',
              WHY_THE_PAPER_RUKF_JITTERS, '']
    sensitivity = sensitivity_table(groups)
    if sensitivity:
        lines += ['## Sensitivity to the noise tuning', '',
                  'The same comparison with the alpha process noise densities of every filter multiplied by 10 and '
                  'by 0.1 (paired with the UKF of the same tuning and seed):', '', sensitivity, '']
    lines += ['## Figures', '']
    for key, (name, caption) in figures.items():
        lines += [f'![{key}]({name})', '', f'*{caption}*', '']
    if (folder / 'omega_s.md').exists():
        lines += [BEYOND_THE_PAPER, '']
    lines += [RUNS_HEADING, '', RUNS_INTRO, '', runs_table(records), '']
    path = folder / 'report.md'
    path.write_text('\n'.join(lines) + '\n')
    return path
