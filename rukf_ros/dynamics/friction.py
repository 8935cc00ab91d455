"""Stribeck friction, paper eq. (29), and its linear-in-parameters basis, eq. (30).

    F_f(omega) = (alpha0 + alpha1 exp(-(omega/omega_s)^2)) sign(omega) + alpha2 omega      (29)
               = stribeck_basis(omega, omega_s)^T alpha,   alpha = [alpha0, alpha1, alpha2]

alpha0 is Coulomb friction (N m), alpha0 + alpha1 the static (breakaway) friction (N m), alpha2 the
viscous coefficient (N m s/rad), omega_s the Stribeck velocity (rad/s).  The paper's basis function
Phi(omega) of eq. (30) is ``-stribeck_basis(omega, omega_s) / J``.

At omega = 0 these formulas give sign(0) = 0, i.e. no friction: the set-valued friction of a stuck
motor is resolved by the Filippov field (``rukf_ros.dynamics.filippov``), not here.
"""
from dataclasses import dataclass

import numpy as np

from .motor_constants import MOTOR

__all__ = ['StribeckFriction', 'friction_torque', 'stribeck_basis', 'stribeck_magnitude']


def _check_omega_s(omega_s):
    omega_s = float(omega_s)
    if not (np.isfinite(omega_s) and omega_s > 0.0):
        raise ValueError(f'omega_s must be a finite positive Stribeck velocity, got {omega_s!r}')
    return omega_s


def stribeck_magnitude(omega, alpha0, alpha1, neg_inv_ws2):
    """The Coulomb + Stribeck magnitude ``alpha0 + alpha1 exp(-(omega/omega_s)^2)`` of eq. (29), numpy, with the
    Stribeck velocity given as ``neg_inv_ws2 = -1 / omega_s^2`` (a constant, or one per column when omega_s is
    estimated): the form the process model's field, its friction and its Filippov twin all evaluate."""
    return alpha0 + alpha1 * np.exp(omega * omega * neg_inv_ws2)


def stribeck_basis(omega, omega_s):
    """Basis of eq. (30): rows ``[sign(w), exp(-(w/omega_s)^2) sign(w), w]``.

    omega: (m,) or scalar (rad/s). Returns (3, m) (or (3,) for a scalar), so that
    ``F_f = alpha @ basis`` for alpha (3,).
    """
    omega_s = _check_omega_s(omega_s)
    omega = np.asarray(omega, dtype=float)
    sign = np.sign(omega)
    return np.stack([sign, np.exp(-np.square(omega / omega_s)) * sign, omega])


def friction_torque(omega, alpha, omega_s):
    """Friction torque of eq. (29) (N m).

    omega: (m,) or scalar; alpha: (3,) shared by all columns, or (3, m) one column each.
    Returns (m,) (or a scalar array for scalar omega).
    """
    omega = np.asarray(omega, dtype=float)
    alpha = np.asarray(alpha, dtype=float)
    if alpha.shape[:1] != (3,) or alpha.ndim > 2:
        raise ValueError(f'alpha must have shape (3,) or (3, m), got {alpha.shape}')
    basis = stribeck_basis(omega, omega_s)
    if alpha.ndim == 1:
        alpha = alpha.reshape((3,) + (1,) * omega.ndim)
    return alpha[0] * basis[0] + alpha[1] * basis[1] + alpha[2] * basis[2]


@dataclass(frozen=True)
class StribeckFriction:
    """Friction parameters of eq. (29); defaults are the project's motor (docs/algorithms.md)."""

    alpha0: float = MOTOR.alpha[0]
    alpha1: float = MOTOR.alpha[1]
    alpha2: float = MOTOR.alpha[2]
    omega_s: float = MOTOR.omega_s

    def __post_init__(self):
        for name in ('alpha0', 'alpha1', 'alpha2'):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f'{name} must be finite, got {value!r}')
        _check_omega_s(self.omega_s)

    @property
    def alpha(self):
        """(3,) array ``[alpha0, alpha1, alpha2]``."""
        return np.array([self.alpha0, self.alpha1, self.alpha2])

    @property
    def static_friction(self):
        """Breakaway torque ``alpha0 + alpha1``: a stuck motor stays stuck while ``|u| <= this``."""
        return self.alpha0 + self.alpha1

    def torque(self, omega):
        """Eq. (29) at omega (m,) or scalar."""
        return friction_torque(omega, self.alpha, self.omega_s)
