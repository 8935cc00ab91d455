"""The paper's three claims, judged from the paired ratios for each window filter against the UKF.

Rules (stated in the report): a part of a claim is "yes" when the 95 % interval of the paired mean ratio
lies on the claimed side of 1, "within noise" when the mean is on the claimed side but the interval
contains 1, "no" otherwise. A claim "held" when every part is yes, "partly held" when some are, "not
shown" when all parts are within noise, "did not hold" otherwise. Claim 3's pattern parts need runs
longer than two envelope half-periods (100 s); shorter runs leave them "not judged".
"""
import math

import numpy as np

from .grouping import BIASED, UNBIASED, select, window_estimators
from .statistics import mean_spread, paired_ratio, percent, values

PERIODIC_REPEATABILITY = 0.5     # RMS(period-to-period change) / in-period std below this: periodic
SETTLING_PAPER = 70.0            # s
SETTLING_FACTOR = 2.0            # "about 70 s": within a factor 2


def _part(ratio) -> str:
    if not math.isfinite(ratio.mean):
        return 'not judged'
    if ratio.side == 'below':
        return 'yes'
    return 'within noise' if ratio.mean < 1.0 else 'no'


def _verdict(parts) -> str:
    judged = [p for p in parts if p != 'not judged']
    if not judged:
        return 'not judged'
    if all(p == 'yes' for p in judged):
        return 'held' if len(judged) == len(parts) else 'held where it could be judged'
    if any(p == 'yes' for p in judged):
        return 'partly held'
    if 'no' not in judged:
        return 'not shown (on the claimed side, within noise)'
    return 'did not hold'


def _ratio_text(ratio) -> str:
    return f'{ratio.text()} ({percent(ratio.mean)}; better in {ratio.wins} of {ratio.n} seeds)'


def claims(groups) -> list:
    """[(title, verdict, explanation)]: the three claims for each window filter present."""
    out = []
    for kind, name in window_estimators(groups):
        ukf_u, ukf_b = select(groups, UNBIASED, 'ukf'), select(groups, BIASED, 'ukf')
        own_u = [recs for k, recs in select(groups, UNBIASED, kind) if k.name == name]
        own_b = [recs for k, recs in select(groups, BIASED, kind) if k.name == name]
        if ukf_u and own_u:
            base, recs = ukf_u[0][1], own_u[0]
            whole = paired_ratio(base, recs, 'rms_tracking')
            low = paired_ratio(base, recs, 'rms_tracking_low_velocity')
            late = paired_ratio(base, recs, 'rms_tracking_low_velocity_after_burn_in')
            parts = [_part(whole), _part(low), 'yes' if low.mean < whole.mean and _part(low) == 'yes' else 'no']
            out.append((
                f'1. {name}, unbiased basis: tracks better than the UKF, most of all at low velocity',
                _verdict(parts),
                f'{name} / UKF RMS tracking error, paired by seed (mean, 95 % interval): whole run '
                f'{_ratio_text(whole)}; low-velocity stretches {_ratio_text(low)}; low-velocity stretches after '
                f'burn-in {_ratio_text(late)}. The advantage is {"" if low.mean < whole.mean else "not "}larger at '
                'low velocity.'))
            spreads = [paired_ratio(base, recs, 'alpha_std_last_period', i) for i in range(3)]
            jitter = [paired_ratio(base, recs, 'alpha_jitter_last_period', i) for i in range(3)]
            errors = [paired_ratio(base, recs, 'alpha_rms_error', i) for i in range(3)]
            out.append((
                f'2. {name}, unbiased basis: parameter estimates less sensitive (smaller spread) than the UKF\'s',
                _verdict([_part(s) for s in spreads]),
                f'{name} / UKF standard deviation of α̂ over the last 50 s: '
                + ', '.join(f'α̂{i} {s.text()} ({s.wins} of {s.n})' for i, s in enumerate(spreads))
                + '; sample-to-sample jitter: ' + ', '.join(f'α̂{i} {j.text()}' for i, j in enumerate(jitter))
                + '; RMS error after burn-in: ' + ', '.join(f'α̂{i} {e.text()}' for i, e in enumerate(errors)) + '.'))
        if ukf_b and own_b:
            base, recs = ukf_b[0][1], own_b[0]
            texts, periodic, settle, unsettled = [], [], [], 0
            for label, group in (('UKF', base), (name, recs)):
                rep0 = mean_spread(values(group, 'alpha_period_repeatability', 0))[0]
                rep2 = mean_spread(values(group, 'alpha_period_repeatability', 2))[0]
                times = values(group, 'alpha_settling_time', 1)   # inf: not settled, nan: run too short
                settling = mean_spread(times)
                judged, never = int(np.sum(~np.isnan(times))), int(np.sum(np.isinf(times)))
                periodic.append((rep0, rep2))
                settle.append(settling[0])
                unsettled += never
                pattern = (f'period-to-period change / in-period spread α̂0 {rep0:.2f}, α̂2 {rep2:.2f}'
                           if math.isfinite(rep0) and math.isfinite(rep2) else 'periodic pattern n/a (runs ≤ 100 s)')
                if not judged:
                    settles = 'settling time n/a (runs ≤ 100 s)'
                elif math.isfinite(settling[0]):
                    settles = (f'α̂1 settles after {settling[0]:.0f} ± {settling[1]:.0f} s in {judged - never} of '
                               f'{judged} seeds')
                else:
                    settles = f'α̂1 settles in none of {judged} seeds'
                texts.append(f'{label}: {pattern}; {settles}')
            reps = np.array(periodic, dtype=float)
            periodic_part = ('not judged' if not np.isfinite(reps).all()
                             else 'yes' if (reps < PERIODIC_REPEATABILITY).all() else 'no')
            settle_mean = float(np.nanmean(settle)) if np.isfinite(settle).any() else math.nan
            settle_part = ('no' if unsettled else 'not judged' if not math.isfinite(settle_mean) else
                           'yes' if SETTLING_PAPER / SETTLING_FACTOR <= settle_mean <= SETTLING_PAPER * SETTLING_FACTOR
                           else 'no')
            whole = paired_ratio(base, recs, 'rms_tracking')
            low = paired_ratio(base, recs, 'rms_tracking_low_velocity')
            parts = [periodic_part, settle_part, _part(whole)]
            out.append((
                f'3. {name}, biased basis (ω_s = 0.01): α̂0, α̂2 periodic over 50 s, α̂1 settles after about 70 s, '
                'tracks slightly better than the UKF', _verdict(parts),
                '; '.join(texts) + f'. Periodic pattern: {periodic_part} (rule: ratio < {PERIODIC_REPEATABILITY}); '
                f'settling near 70 s: {settle_part} (rule: every seed settles, the mean within a factor '
                f'{SETTLING_FACTOR:g}); {name} / UKF RMS '
                f'tracking error {_ratio_text(whole)}, low-velocity stretches {_ratio_text(low)}.'))
    return out
