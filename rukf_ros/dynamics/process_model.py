"""The estimator's process model F(X, u): one Euler step of the motor's Filippov field.

Layouts (``layout=``):
- ``'theta_omega_alpha'``: x = [theta, omega, alpha0, alpha1, alpha2], measurement the angle;
- ``'omega_alpha'`` (the paper's): x = [omega, alpha0, alpha1, alpha2], measurement omega;
- ``'theta_omega_alpha_log_omega_s'``: x = [theta, omega, alpha0, alpha1, alpha2, log omega_s], measurement the
  angle: the Stribeck velocity is estimated too. Its logarithm is the state, so every sigma point has a positive
  omega_s: F reads each column's own ``omega_s = exp(x[5])`` (log omega_s clipped to [-20, 20] inside F, so
  that no column overflows), and the constructor's ``omega_s`` is not used.
The friction parameters (and log omega_s) are random walks (constant in F; their drift is in
``process_noise``). In the fixed layouts the model's Stribeck velocity ``omega_s`` is a parameter: 2.4 is the
unbiased basis, 0.01 the biased one.

The field per column j is the motor's (see ``motor.py``) with that column's own alpha, so the surface
``sigma = omega`` has jump ``-2 s_j(omega) / J``, ``s_j = alpha0_j + alpha1_j exp(-(omega/omega_s)^2)``, the
closed-form eq. (11) weight ``mu_j = (u + s_j - alpha2_j omega) / (2 s_j)`` and the local eq. (6) band
``eps_j = h (|u| + |alpha0_j + alpha1_j|) / J`` for the substep h. ``__call__`` evaluates this with a few
numpy operations on whole rows; ``filippov_system(dt)`` builds the same model on the general
``FilippovSystem`` and the tests prove the two equal to rounding.

Sigma points with negative or zero friction parameters: the field stays finite. With ``s_j < 0`` the
jump points away from the surface (physically meaningless "negative friction"): omega = 0 repels, so
such a column never sticks -- it keeps the field of its own side (omega > 0, or else the omega < 0
side), like the general system. With ``s_j == 0`` exactly the jump vanishes, eq. (11) is singular and
the column takes the eq. (8) sign rule -- the same documented fallback as the general system, which for a
zero jump gives the continuous field ``(u - alpha2 omega) / J``. Non-finite states raise ValueError.
"""
import math

import numpy as np

from .filippov import DiscontinuitySurface, FilippovSystem
from .friction import stribeck_magnitude
from .motor_constants import MOTOR

__all__ = ['MotorProcessModel']

#: |log omega_s| beyond this is clipped inside F (omega_s within [2e-9, 5e8] rad/s): no overflow.
LOG_OMEGA_S_LIMIT = 20.0

_LAYOUTS = {
    'theta_omega_alpha': ('theta', 'omega', 'alpha0', 'alpha1', 'alpha2'),
    'omega_alpha': ('omega', 'alpha0', 'alpha1', 'alpha2'),
    'theta_omega_alpha_log_omega_s': ('theta', 'omega', 'alpha0', 'alpha1', 'alpha2', 'log_omega_s'),
}


def _positive(name, value):
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f'{name} must be finite and positive, got {value!r}')
    return value


def _all_finite(X):
    """Whether every entry of the float array X is finite, in one BLAS call (the hot-path check).

    x . x is NaN/Inf iff some entry is NaN/Inf -- or the sum of squares overflows (|x| > ~1e154), which
    the exact elementwise test then settles.
    """
    return math.isfinite(np.vdot(X, X)) or bool(np.isfinite(X).all())


def _non_negative(name, value, size):
    arr = np.broadcast_to(np.asarray(value, dtype=float), (size,)).copy()
    if not (np.all(np.isfinite(arr)) and np.all(arr >= 0.0)):
        raise ValueError(f'{name} must be finite and >= 0, got {value!r}')
    return arr


class MotorProcessModel:
    """F(X (n,m), u) -> (n,m) for the motor with friction parameters in the state.

    J (kg m^2), omega_s (rad/s, the model's Stribeck velocity), dt nominal step (s), max_substep (s):
    a step longer than this is split into ``ceil(dt / max_substep)`` equal Euler substeps.
    Spectral densities of the continuous process noise (``process_noise``): q_theta (rad^2/s) white
    noise on dtheta/dt, q_omega (rad^2/s^3) white noise on domega/dt, q_alpha (3,) or scalar
    (N^2 m^2/s) random-walk rates of alpha0..alpha2, q_log_omega_s (1/s) the random-walk rate of log omega_s
    (its layout only).
    """

    def __init__(self, J=MOTOR.J, omega_s=MOTOR.omega_s, dt=1e-3, max_substep=1e-3, layout='theta_omega_alpha', *,
                 q_theta=1e-8, q_omega=1e-2, q_alpha=(1e-4, 1e-4, 1e-6), q_log_omega_s=1e-3):
        if layout not in _LAYOUTS:
            raise ValueError(f'layout must be one of {sorted(_LAYOUTS)}, got {layout!r}')
        self.J = _positive('J', J)
        self.omega_s = _positive('omega_s', omega_s)
        self.dt = _positive('dt', dt)
        self.max_substep = _positive('max_substep', max_substep)
        self.layout = layout
        self.state_names = _LAYOUTS[layout]
        self.n = len(self.state_names)
        self.q_theta = float(_non_negative('q_theta', q_theta, 1)[0])
        self.q_omega = float(_non_negative('q_omega', q_omega, 1)[0])
        self.q_alpha = _non_negative('q_alpha', q_alpha, 3)
        self.q_log_omega_s = float(_non_negative('q_log_omega_s', q_log_omega_s, 1)[0])
        self._has_theta = layout != 'omega_alpha'
        self.estimates_omega_s = layout == 'theta_omega_alpha_log_omega_s'
        self._iw = 1 if self._has_theta else 0                   # row of omega; alpha follows it
        self._inv_ws = 1.0 / self.omega_s
        # Constants of the hot path as 0-d arrays (see _substeps): exp(-(omega/omega_s)^2) = exp(omega^2 * this).
        self._neg_inv_ws2 = np.array(-self._inv_ws * self._inv_ws)
        self._zero = np.array(0.0)
        self._substeps_dt = None
        self.p = 1
        self.measurement_names = ('theta',) if self._has_theta else ('omega',)

    # -- input handling ----------------------------------------------------------------------------
    def _split_input(self, u):
        if isinstance(u, tuple):
            if len(u) != 2:
                raise ValueError(f'u must be torque or (torque, dt), got a tuple of length {len(u)}')
            torque, dt = u
            dt = float(dt)
            if not (math.isfinite(dt) and dt >= 0.0):
                raise ValueError(f'dt in u=(torque, dt) must be finite and >= 0, got {dt!r}')
        else:
            torque, dt = u, self.dt
        if torque is None:
            raise ValueError('u must carry a torque (N m), got None')
        if isinstance(torque, (float, int)):
            torque = float(torque)
            if not math.isfinite(torque):
                raise ValueError(f'torque must be finite, got {torque!r}')
            abs_torque = abs(torque)
        else:
            torque = np.asarray(torque, dtype=float)
            if torque.ndim > 1 or not np.all(np.isfinite(torque)):
                raise ValueError(f'torque must be a finite scalar or (m,) array, got shape {torque.shape}')
            abs_torque = np.abs(torque)
        return torque, abs_torque, dt

    def _check_state(self, X):
        X = np.asarray(X, dtype=float)
        if X.ndim != 2 or X.shape[0] != self.n:
            raise ValueError(f'X must have shape ({self.n}, m) for layout {self.layout!r}, got {X.shape}')
        if not _all_finite(X):
            raise ValueError('X contains NaN/Inf')
        return X

    # -- F -----------------------------------------------------------------------------------------
    def __call__(self, X, u):
        """One step of length dt (nominal, or the dt in ``u = (torque, dt)``): X (n,m) -> (n,m).

        Only the theta and omega rows change (the alpha rows are random walks); the alpha rows are
        copied through.
        """
        X = self._check_state(X)
        torque, abs_torque, dt = self._split_input(u)
        out = X.copy()
        if dt == 0.0:
            return out
        steps, h, h_over_J = self._substeps(dt)
        iw = self._iw
        a0, a1, a2 = X[iw + 1], X[iw + 2], X[iw + 3]
        neg_inv_ws2 = self._neg_inverse_square_omega_s(X)
        eps = (abs_torque + np.abs(a0 + a1)) * h_over_J         # local eq. (6), per column
        theta = X[0] if self._has_theta else None
        omega = X[iw]
        for _ in range(steps):
            new_omega = self._omega_substep(omega, a0, a1, a2, torque, eps, h_over_J, neg_inv_ws2)
            if theta is not None:
                theta = theta + h * omega
            omega = new_omega
        if theta is not None:
            out[0] = theta
        out[iw] = omega
        return out

    def _neg_inverse_square_omega_s(self, X):
        """-1 / omega_s^2: the model's constant (0-d), or each column's -exp(-2 log omega_s) (m,)."""
        if self.estimates_omega_s:
            return -np.exp(-2.0 * np.clip(X[5], -LOG_OMEGA_S_LIMIT, LOG_OMEGA_S_LIMIT))
        return self._neg_inv_ws2

    def _substeps(self, dt):
        """(number of substeps, substep h, h / J) for a step dt; h and h / J as 0-d arrays, because numpy
        multiplies an array by a 0-d array measurably faster than by a Python float (same result)."""
        if dt != self._substeps_dt:   # a constant-rate stream computes these once
            steps = max(1, math.ceil(dt / self.max_substep - 1e-9))
            h = dt / steps
            self._substeps_dt = dt
            self._substeps_value = (steps, np.array(h), np.array(h / self.J))
        return self._substeps_value

    def _omega_substep(self, omega, a0, a1, a2, torque, eps, h_over_J, neg_inv_ws2):
        """omega (m,) after one Euler substep h of the Filippov field; a0, a1, a2, eps (m,), torque
        scalar or (m,), h_over_J = h / J, neg_inv_ws2 = -1 / omega_s^2 (0-d or (m,))."""
        zero = self._zero
        s = stribeck_magnitude(omega, a0, a1, neg_inv_ws2)
        num = torque - a2 * omega + s                           # J (f_orig)_omega
        two_s = s + s                                           # -J Delta_omega
        band = np.abs(omega) < eps
        # Off the band the eq. (8) sign rule: 2 s mu = 2 s for omega > 0, 0 for omega < 0. (omega = 0
        # is off the band only if eps = 0, i.e. u = 0 and alpha0 + alpha1 = 0 = s, so the
        # (sign(0) + 1) / 2 = 1/2 weight contributes 0 there too.)
        jump_part = two_s * (omega > zero)                      # -J Delta mu
        if not np.count_nonzero(band):   # (cheaper than band.any() on short rows)
            # The common case (every column slipping): the in-band rules below would change nothing;
            # skipping them is what makes this path cheap.
            return omega + (num - jump_part) * h_over_J
        # On the band 2 s mu with mu = num / (2 s) clipped to [0, 1] (eq. (13) sign rule outside),
        # written without the division so that s == 0 (singular, Delta = 0) needs no special case.
        # s < 0 repels (grad . Delta = -2 s / J > 0): no sliding, the field of the column's own side,
        # omega > 0 or not -- the off-band value already in jump_part.
        in_band = np.minimum(np.maximum(num, zero), two_s)
        repelling = s < zero
        np.copyto(in_band, jump_part, where=repelling)
        np.copyto(jump_part, in_band, where=band)
        sliding = band & (in_band == num) & (s > zero)
        # Sliding columns: the averaged field is zero and the deadbeat attraction (C = 1/h) takes
        # omega to the surface in this step (omega - omega is exactly 0).
        delta = (num - jump_part) * h_over_J
        new_omega = omega + delta
        np.copyto(new_omega, delta, where=sliding)
        return new_omega

    def measure(self, X):
        """H(X (n,m)) -> (1,m): the angle (theta layout) or omega (the paper's layout)."""
        X = np.asarray(X, dtype=float)
        return X[0:1].copy()

    @property
    def measurement_matrix(self):
        """(1, n) H of the linear measurement ``measure(X) == H @ X``: the first state (angle or omega).

        Give it to the filters as ``measurement_matrix=`` for their closed-form linear update.
        """
        return np.eye(1, self.n)

    def process_noise(self, dt=None):
        """(n,n) Q for a step of dt (default the nominal): the integrated continuous white noise.

        theta/omega block for white noise q_omega on domega/dt plus q_theta on dtheta/dt:
        ``[[q_theta dt + q_omega dt^3/3, q_omega dt^2/2], [q_omega dt^2/2, q_omega dt]]``; alpha: q_alpha dt.
        """
        dt = self.dt if dt is None else float(dt)
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f'dt must be finite and >= 0, got {dt!r}')
        Q = np.zeros((self.n, self.n))
        iw = self._iw
        if self._has_theta:
            try:
                Q[0, 0] = self.q_theta * dt + self.q_omega * dt ** 3 / 3.0
                Q[0, 1] = Q[1, 0] = self.q_omega * dt ** 2 / 2.0
            except OverflowError:                # (a float power raises where a product would give inf)
                raise ValueError(f'dt {dt!r} s is too long: the process noise over it overflows') from None
        Q[iw, iw] = self.q_omega * dt
        Q[iw + 1:iw + 4, iw + 1:iw + 4] = np.diag(self.q_alpha * dt)
        if self.estimates_omega_s:
            Q[5, 5] = self.q_log_omega_s * dt
        return Q

    def friction(self, X):
        """Eq. (29) at each column with its own alpha: X (n,m) -> (m,) (N m)."""
        X = np.asarray(X, dtype=float)
        iw = self._iw
        omega = X[iw]
        sign = np.sign(omega)
        magnitude = stribeck_magnitude(omega, X[iw + 1], X[iw + 2], self._neg_inverse_square_omega_s(X))
        return magnitude * sign + X[iw + 3] * omega

    # -- the same model on the general machinery (for tests and as a reference) -------------------
    def filippov_system(self, dt=None, **options):
        """The model's field on FilippovSystem for the Euler step dt (default: the substep of the nominal
        step); ``F(X, torque)`` with one substep equals ``X + dt * system.field(X, 0, torque)``."""
        if dt is None:
            dt = self.dt / max(1, math.ceil(self.dt / self.max_substep - 1e-9))
        iw, J, has_theta = self._iw, self.J, self._has_theta
        neg_inv_ws2 = self._neg_inverse_square_omega_s

        def stribeck(X):
            return stribeck_magnitude(X[iw], X[iw + 1], X[iw + 2], neg_inv_ws2(X))

        def f_orig(X, t, u):                                     # omega < 0 side
            f = np.zeros_like(X)
            if has_theta:
                f[0] = X[iw]
            f[iw] = (u - X[iw + 3] * X[iw] + stribeck(X)) / J
            return f

        def jump(X, t, u):
            d = np.zeros_like(X)
            d[iw] = -2.0 * stribeck(X) / J
            return d

        def gradient(X):
            g = np.zeros_like(X)
            g[iw] = 1.0
            return g

        surface = DiscontinuitySurface(sigma=lambda X: X[iw].copy(), gradient=gradient, jump=jump,
                                       name='omega = 0')
        return FilippovSystem(f_orig, [surface], dt, **options)
