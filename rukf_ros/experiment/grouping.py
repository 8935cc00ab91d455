"""Run records of the paper report grouped by configuration: which filter, which basis, which noise tuning.

A record is what ``rukf-experiment paper`` saves per run (settings under ``config``, metrics under
``summary``). Groups are keyed by :class:`GroupKey`; the display names say what each filter is.
"""
from collections import OrderedDict
from typing import NamedTuple

from rukf_ros.dynamics.motor_constants import BIASED_OMEGA_S, MOTOR

UNBIASED = MOTOR.omega_s
BIASED = BIASED_OMEGA_S
#: The default alpha process noise densities; the sensitivity runs scale all three by one factor.
DEFAULT_ALPHA_NOISE = (1e-4, 1e-4, 1e-6)
ESTIMATOR_ORDER = ('ukf', 'rukf', 'irukf')


class GroupKey(NamedTuple):
    alpha_scale: float      # alpha process noise / default
    omega_s: float          # the estimator's Stribeck velocity (basis)
    estimator: str          # 'ukf', 'rukf' or 'irukf'
    name: str               # display name


def alpha_scale(estimator_config: dict) -> float:
    """Factor of the record's alpha process noise over the default (1.0 if not one common factor)."""
    ratios = {float(f'{q / d:.6g}') for q, d in zip(estimator_config['alpha_noise_density'], DEFAULT_ALPHA_NOISE)}
    return ratios.pop() if len(ratios) == 1 else 1.0


def display_name(estimator_config: dict) -> str:
    kind = estimator_config['estimator']
    if kind == 'rukf':
        return f"paper RUKF (h = {estimator_config['horizon']})"
    if kind == 'irukf':
        name = f"iterated RUKF (h = {estimator_config['horizon']}, M = {estimator_config.get('iterations', 2)}"
        tau = estimator_config.get('alpha_noise_adaptation', 0.0)
        return name + (f', adaptive α noise τ = {tau:g} s)' if tau else ')')
    return 'UKF'


def group_key(record) -> GroupKey:
    est = record['config']['estimator']
    return GroupKey(alpha_scale(est), est['omega_s'], est['estimator'], display_name(est))


def group_records(records):
    """OrderedDict GroupKey -> records sorted by seed: default tuning first, unbiased before biased, then
    UKF, paper RUKF, iterated RUKF."""
    groups = {}
    for record in records:
        groups.setdefault(group_key(record), []).append(record)

    def order(key):
        kind = ESTIMATOR_ORDER.index(key.estimator) if key.estimator in ESTIMATOR_ORDER else len(ESTIMATOR_ORDER)
        return (key.alpha_scale != 1.0, key.alpha_scale, -key.omega_s, kind, key.name)

    return OrderedDict((k, sorted(groups[k], key=lambda r: r['config']['seed'])) for k in sorted(groups, key=order))


def basis_label(omega_s: float) -> str:
    return f'{"unbiased" if abs(omega_s - UNBIASED) < 1e-12 else "biased"} (ω_s = {omega_s:g})'


def select(groups, omega_s: float, estimator: str, scale: float = 1.0):
    """[(key, records)] of the groups of one basis, filter kind and tuning (several horizons may match)."""
    return [(k, recs) for k, recs in groups.items()
            if k.estimator == estimator and abs(k.omega_s - omega_s) < 1e-12 and abs(k.alpha_scale - scale) < 1e-9]


def window_estimators(groups, scale: float = 1.0):
    """Display names (and kinds) of the window filters present, in report order: [(estimator, name)]."""
    seen = OrderedDict()
    for k in groups:
        if k.estimator != 'ukf' and abs(k.alpha_scale - scale) < 1e-9:
            seen.setdefault((k.estimator, k.name), None)
    return list(seen)
