"""The project's motor (docs/algorithms.md): the one place its physical constants are written.

The simulated plant, the estimator's model, the controller's feed-forward and compensation, and the
offline experiment all start from :data:`MOTOR`; a test greps the package for the numbers typed out
again. :data:`BIASED_OMEGA_S` is the paper's biased friction basis (an estimator setting, not the motor).
"""
from dataclasses import dataclass


@dataclass(frozen=True)
class MotorConstants:
    """Inertia ``J`` (kg m^2), Stribeck friction ``alpha`` = (alpha0 (N m), alpha1 (N m), alpha2
    (N m s/rad)), Stribeck velocity ``omega_s`` (rad/s), encoder ``counts_per_rev``."""

    J: float = 0.01
    alpha: tuple[float, float, float] = (0.3, 0.2, 0.02)
    omega_s: float = 2.4
    counts_per_rev: int = 4096


#: The motor of the paper's experiment and of every default in the package.
MOTOR = MotorConstants()

#: The paper's biased Stribeck velocity of the estimator's friction basis (rad/s), against the true MOTOR.omega_s.
BIASED_OMEGA_S = 0.01
