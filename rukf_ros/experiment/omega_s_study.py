"""Beyond the paper: the Stribeck velocity estimated online, and the friction parameters kept non-negative.

The study's grid (:func:`study_configs`), for each seed and each filter:

- ``estimated``: omega_s estimated (state log omega_s), starting from the biased 0.01 (the alphas are kept >= 0,
  as always with omega_s estimated);
- ``unbiased`` / ``biased``: omega_s held at 2.4 (the truth) / 0.01, the paper's two bases, the yardsticks;
- ``unbiased, constrained``: the unbiased basis with ``constrain_alpha`` (alpha >= 0), for the filters given in
  ``constrained`` (the UKF and the default window filter: what a user would turn on).

The runs are ordinary closed-loop runs (:func:`rukf_ros.experiment.cli.simulate_and_save`); one that is already
saved in the output folder is reused, so an interrupted study resumes where it stopped.
"""
from dataclasses import dataclass

from .grouping import BIASED as BIASED_OMEGA_S
from .grouping import UNBIASED as UNBIASED_OMEGA_S


@dataclass(frozen=True)
class Variant:
    """One column of the study: how omega_s is treated and whether alpha is constrained."""

    name: str
    omega_s: float
    estimate_omega_s: bool
    constrain_alpha: bool


VARIANTS = (
    Variant('estimated', BIASED_OMEGA_S, True, False),
    Variant('unbiased', UNBIASED_OMEGA_S, False, False),
    Variant('biased', BIASED_OMEGA_S, False, False),
    Variant('unbiased, constrained', UNBIASED_OMEGA_S, False, True),
)


def variant_of(estimator_config: dict) -> Variant:
    """The study variant of a run from its saved estimator settings (a dict of FrictionEstimatorConfig)."""
    for variant in VARIANTS:
        if (bool(estimator_config['estimate_omega_s']) == variant.estimate_omega_s
                and bool(estimator_config.get('constrain_alpha', False)) == variant.constrain_alpha
                and abs(float(estimator_config['omega_s']) - variant.omega_s) < 1e-12):
            return variant
    raise ValueError(f"not a run of the omega_s study: omega_s {estimator_config['omega_s']}, "
                     f"estimate_omega_s {estimator_config['estimate_omega_s']}")


def study_configs(seeds: int, duration: float, estimators: tuple[str, ...] = ('ukf', 'rukf', 'irukf'),
                  constrained: tuple[str, ...] = ('ukf', 'irukf'), horizon: int = 4, iterations: int = 2) -> list:
    """The study's closed-loop configurations, seed-major (an interrupted study leaves complete seeds), the
    unconstrained variants of every seed before any constrained one."""
    from rukf_ros.experiment.cli import make_config
    configs = []
    for with_constraints in (False, True):
        for seed in range(seeds):
            for variant in VARIANTS:
                if variant.constrain_alpha != with_constraints:
                    continue
                for estimator in (constrained if with_constraints else estimators):
                    configs.append(make_config(estimator, horizon, variant.omega_s, duration, seed,
                                               iterations=iterations, estimate_omega_s=variant.estimate_omega_s,
                                               constrain_alpha=variant.constrain_alpha))
    return configs
