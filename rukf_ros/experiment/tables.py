"""Markdown tables of the paper report: results per configuration, paired ratios against the UKF with
intervals, per-seed ratios, sample-to-sample jitter, and the noise-tuning sensitivity."""
from .grouping import BIASED, UNBIASED, basis_label, select, window_estimators
from .statistics import fmt, paired_ratio, values

#: (label, summary metric, index or None, scale) of the paired-ratio table's columns.
PAIRED_COLUMNS = (
    ('tracking', 'rms_tracking', None),
    ('tracking, low velocity', 'rms_tracking_low_velocity', None),
    ('low velocity after burn-in', 'rms_tracking_low_velocity_after_burn_in', None),
    ('α̂0 error', 'alpha_rms_error', 0), ('α̂1 error', 'alpha_rms_error', 1), ('α̂2 error', 'alpha_rms_error', 2),
    ('α̂0 jitter', 'alpha_jitter_last_period', 0), ('α̂1 jitter', 'alpha_jitter_last_period', 1),
    ('α̂2 jitter', 'alpha_jitter_last_period', 2),
)


def _table(head, rows) -> str:
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    lines += ['| ' + ' | '.join(row) + ' |' for row in rows]
    return '\n'.join(lines)


def results_table(groups, scale=1.0) -> str:
    head = ('configuration', 'seeds', 'RMS tracking (mrad)', 'low velocity (mrad)', 'low velocity after burn-in (mrad)',
            'RMS err. α̂0 (mN m)', 'RMS err. α̂1 (mN m)', 'RMS err. α̂2 (mN m s/rad)', 'std α̂0 (mN m)',
            'std α̂1 (mN m)', 'std α̂2 (mN m s/rad)', 'RMS err. F̂f (mN m)', '× real time')
    rows = []
    for key, recs in groups.items():
        if abs(key.alpha_scale - scale) > 1e-9:
            continue
        errors = [fmt(values(recs, 'alpha_rms_error', i), 1e3) for i in range(3)]
        if key.omega_s != UNBIASED:
            errors = [f'({v})' for v in errors]    # no true value exists for a biased basis
        rows.append([f'{key.name}, {basis_label(key.omega_s)}', str(len(recs)),
                     fmt(values(recs, 'rms_tracking'), 1e3), fmt(values(recs, 'rms_tracking_low_velocity'), 1e3),
                     fmt(values(recs, 'rms_tracking_low_velocity_after_burn_in'), 1e3), *errors,
                     *[fmt(values(recs, 'alpha_std_last_period', i), 1e3) for i in range(3)],
                     fmt(values(recs, 'friction_rms_error'), 1e3),
                     fmt(values(recs, 'real_time_factor', source=None))])
    return _table(head, rows)


def _against_ukf(groups, scale=1.0):
    """``(omega_s, name, ukf_records, records)`` for each window filter of each basis that has a UKF run of the same
    tuning, in report order."""
    for omega_s in (UNBIASED, BIASED):
        ukf = select(groups, omega_s, 'ukf', scale)
        if not ukf:
            continue
        for kind, name in window_estimators(groups, scale):
            for key, recs in select(groups, omega_s, kind, scale):
                if key.name == name:
                    yield omega_s, name, ukf[0][1], recs


def paired_table(groups, scale=1.0) -> str:
    """Mean per-seed ratio window filter / UKF with its 95 % t interval, and in how many seeds it is < 1."""
    head = ('filter / UKF', 'basis', *[label for label, _, _ in PAIRED_COLUMNS])
    rows = []
    for omega_s, name, ukf, recs in _against_ukf(groups, scale):
        cells = []
        for _, metric, index in PAIRED_COLUMNS:
            ratio = paired_ratio(ukf, recs, metric, index)
            cells.append(f'{ratio.text()} ({ratio.wins}/{ratio.n})')
        rows.append([name, basis_label(omega_s), *cells])
    return _table(head, rows)


def per_seed_table(groups, metric='rms_tracking', scale=1.0) -> str:
    """Per-seed ratio window filter / UKF of one metric: one row per filter and basis, one column per seed."""
    rows, seeds = [], set()
    for omega_s, name, ukf, recs in _against_ukf(groups, scale):
        ratio = paired_ratio(ukf, recs, metric)
        seeds |= set(ratio.per_seed)
        rows.append((name, omega_s, ratio.per_seed))
    seeds = sorted(seeds)
    head = ('filter / UKF', 'basis', *[f'seed {s}' for s in seeds])
    return _table(head, [[name, basis_label(ws), *[f'{per.get(s, float("nan")):.3f}' for s in seeds]]
                         for name, ws, per in rows])


def jitter_table(groups, scale=1.0) -> str:
    head = ('configuration', 'jitter α̂0 (mN m)', 'jitter α̂1 (mN m)', 'jitter α̂2 (mN m s/rad)')
    rows = [[f'{key.name}, {basis_label(key.omega_s)}',
             *[fmt(values(recs, 'alpha_jitter_last_period', i), 1e3) for i in range(3)]]
            for key, recs in groups.items() if abs(key.alpha_scale - scale) < 1e-9]
    return _table(head, rows)


def sensitivity_table(groups) -> str:
    """For each alpha-noise factor other than 1: ratios to the UKF of the same tuning and seeds."""
    scales = sorted({k.alpha_scale for k in groups if abs(k.alpha_scale - 1.0) > 1e-9}, reverse=True)
    head = ('alpha process noise', 'filter / UKF', 'basis', 'tracking', 'tracking, low velocity', 'α̂1 jitter',
            'seeds')
    rows = []
    for scale in scales:
        for omega_s, name, ukf, recs in _against_ukf(groups, scale):
            track = paired_ratio(ukf, recs, 'rms_tracking')
            low = paired_ratio(ukf, recs, 'rms_tracking_low_velocity')
            jitter = paired_ratio(ukf, recs, 'alpha_jitter_last_period', 1)
            rows.append([f'× {scale:g}', name, basis_label(omega_s), track.text(), low.text(), jitter.text(),
                         ', '.join(str(s) for s in track.per_seed)])
    return _table(head, rows) if rows else ''
