"""Statistics of the paper report: per-seed paired ratios against the UKF, with a t interval over seeds.

Every comparison pairs runs of the same seed (the same disturbance sequence and encoder grid), so the
seed-to-seed spread of the plant cancels; the interval is the 95 % Student-t interval of the mean ratio
over the seeds (n - 1 degrees of freedom).
"""
import math
from typing import NamedTuple

import numpy as np
from scipy import stats

CONFIDENCE = 0.95


def metric(record, name, index=None, source='summary') -> float:
    value = record[source][name] if source else record[name]
    return float(value[index] if index is not None else value)


def values(records, name, index=None, source='summary') -> np.ndarray:
    return np.array([metric(r, name, index, source) for r in records], dtype=float)


def mean_spread(x):
    """(mean, sample standard deviation) of the finite entries; (nan, nan) if there are none."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan
    return float(np.mean(x)), (float(np.std(x, ddof=1)) if x.size > 1 else 0.0)


def fmt(x, scale=1.0, digits=3) -> str:
    mean, spread = mean_spread(np.asarray(x, dtype=float) * scale)
    return 'n/a' if not math.isfinite(mean) else f'{mean:.{digits}g} ± {spread:.2g}'


class Ratio(NamedTuple):
    """Mean over seeds of the per-seed ratio (window filter / UKF), its 95 % t interval, how many seeds
    the ratio is < 1 in, the number of seeds, and the per-seed ratios {seed: ratio}."""

    mean: float
    low: float
    high: float
    wins: int
    n: int
    per_seed: dict

    @property
    def side(self) -> str:
        """'below' (interval below 1), 'above' (interval above 1) or 'within' (interval contains 1)."""
        if not math.isfinite(self.mean):
            return 'n/a'
        if self.high < 1.0:
            return 'below'
        if self.low > 1.0:
            return 'above'
        return 'within'

    def text(self, digits=3) -> str:
        if not math.isfinite(self.mean):
            return 'n/a'
        if self.n < 2:
            return f'{self.mean:.{digits}f} (1 seed)'
        return f'{self.mean:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]'


def t_interval(x):
    """(mean, low, high) of the 95 % t interval of the mean of ``x`` (finite entries)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(np.mean(x))
    if x.size < 2:
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.5 + CONFIDENCE / 2, x.size - 1) * np.std(x, ddof=1) / math.sqrt(x.size))
    return mean, mean - half, mean + half


def paired_ratio(baseline, other, name, index=None) -> Ratio:
    """Per-seed ratio other / baseline of a summary metric over the seeds both have."""
    by_seed = {r['config']['seed']: r for r in baseline}
    per_seed = {}
    for r in other:
        seed = r['config']['seed']
        if seed not in by_seed:
            continue
        base, value = metric(by_seed[seed], name, index), metric(r, name, index)
        if base > 0 and math.isfinite(base) and math.isfinite(value):
            per_seed[seed] = value / base
    ratios = np.array(list(per_seed.values()))
    mean, low, high = t_interval(ratios)
    return Ratio(mean, low, high, int(np.sum(ratios < 1.0)), len(per_seed), dict(sorted(per_seed.items())))


def percent(ratio: float) -> str:
    return 'n/a' if not math.isfinite(ratio) else f'{abs(1 - ratio) * 100:.1f} % {"lower" if ratio < 1 else "higher"}'
