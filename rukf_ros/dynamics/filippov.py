"""Filippov vector field for N discontinuity surfaces (paper Section 2) and a fixed-step integrator.

A discontinuous field is written as (eq. 7-8)

    f(x, t) = f_orig(x, t) + sum_i Delta_i(x, t) mu_i(x),   mu_i = 1 if sigma_i > 0, 0 if sigma_i < 0,

``f_orig`` being the field where every sigma_i < 0 and ``Delta_i`` the jump across surface i. Explicit
Euler on this field chatters around a sliding surface with amplitude up to eps_max of eq. (6):
``eps_i = sup |sigma_i(x_s + f(x -> x_s) dt)|`` over the one-sided limits at points x_s of the surface.

``FilippovSystem.field`` evaluates the averaged field of eq. (11)-(13):

1. Active set S: surfaces on their sliding band ``|sigma_i| < eps_i``. Outside it mu_i is the sign rule
   ``(sign(sigma_i) + 1) / 2`` and enters ``f_tilde = f_orig + sum_{k not in S} Delta_k mu_k``.
2. Joint solve for mu_S from the sliding condition grad(sigma_i) . f = 0 for i in S, eq. (9):
   ``A mu_S = -b`` with ``A_ij = grad(sigma_i) . Delta_j`` and ``b_i = grad(sigma_i) . f_tilde``.
   NOTE the minus sign: eq. (11) as printed omits it; (9) gives mu = -A^{-1} b. (Check on the motor,
   sigma = omega: mu = (u + a0 + a1) / (2 (a0 + a1)), inside [0, 1] exactly when |u| <= a0 + a1, the
   stick condition; without the minus it would be negative for a stuck motor.)
3. Sign rule for mu_i outside [0, 1] (the set S'): ``mu_i = (sign(mu_i) + 1) / 2`` (eq. 13; eq. 12 as
   printed drops the ``+ 1``), i.e. 1 above the range and 0 below it: the state crosses that surface.
   Refinement over the paper: the remaining surfaces are then solved again with the S' terms moved into
   f_tilde (the paper keeps the first joint solution, whose mu would still contain the crossed surface's
   meaningless value). For one surface, or when S' is empty, this is exactly the paper's rule.
4. Attraction ``- sum_{i in S \\ S'} C_i sigma_i grad(sigma_i)^T`` with ``C_i = gain / (dt |grad sigma_i|^2)``.
   Why this C: on a sliding surface the averaged part keeps sigma constant, so one explicit Euler step
   of length dt changes sigma by ``-gain * sigma`` (to first order in the step): gain = 1 (default)
   puts a linear surface exactly back on sigma = 0 in one step (deadbeat); gains in (0, 1) approach it
   monotonically; gains above 1 would overshoot to the other side (chattering again) and are rejected.
   With several non-orthogonal active gradients the surfaces couple; use gain < 1 there if steps overshoot.

Band widths eps_i: by default eq. (6) is evaluated *locally* for every column: x_s is the Newton
projection ``x - sigma_i grad_i / |grad_i|^2`` of the column onto surface i, the one-sided fields there
use the sign rule for the other surfaces, and ``eps_i = max(|sigma_i(x_s + f_- dt)|, |sigma_i(x_s + f_+
dt)|)``. This covers non-autonomous inputs (the current u) and state-dependent jumps (e.g. friction
parameters carried in the state). A fixed (N,) band can be passed instead (``eps=``), and
``FilippovSystem.eps_max`` gives the global sup of eq. (6) over a set of surface points.

Everything is vectorised over columns: states are (n, m), m columns (e.g. sigma points) at once; the
user callables take and return column arrays. Evaluating m columns together gives bit-for-bit the same
result as evaluating them one at a time.

Bad input (all ``ValueError`` with a one-line reason): non-finite states or callable outputs, callables
returning the wrong shape, a surface gradient that vanishes at a column. A singular eq. (11) system
(e.g. a jump tangential to its surface, or a zero jump) is by default handled by the documented
fallback ``on_singular='fallback'``: the active surfaces of that column drop to the eq. (8) sign rule
(no sliding mode is possible there, and for a zero jump mu does not matter); ``on_singular='raise'``
raises instead. The result is never NaN.
"""
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

__all__ = ['DiscontinuitySurface', 'FilippovSystem', 'FieldEvaluation', 'integrate_fixed_step']


@dataclass(frozen=True)
class DiscontinuitySurface:
    """One surface sigma(x) = 0 of a discontinuous field.

    sigma(X (n,m)) -> (m,); gradient(X (n,m)) -> (n,m), column j = d sigma / dx at X[:, j];
    jump(X (n,m), t, u) -> (n,m): field on the sigma > 0 side minus the field on the sigma < 0 side.
    """

    sigma: Callable
    gradient: Callable
    jump: Callable
    name: str = ''


class FieldEvaluation(NamedTuple):
    """Everything ``FilippovSystem.evaluate`` computed, for diagnostics and tests.

    field (n,m); mu (N,m) the weights used; eps (N,m) band widths; active (N,m) |sigma| < eps;
    sliding (N,m) active with mu in [0, 1] (the set S \\ S'); singular (m,) columns where the eq. (11)
    system was singular and the fallback was used.
    """

    field: np.ndarray
    mu: np.ndarray
    eps: np.ndarray
    active: np.ndarray
    sliding: np.ndarray
    singular: np.ndarray


def _rowdot(a, b):
    """Sum over the state axis (-2) in a fixed order, so that results do not depend on m."""
    acc = a[..., 0, :] * b[..., 0, :]
    for row in range(1, a.shape[-2]):
        acc = acc + a[..., row, :] * b[..., row, :]
    return acc


class FilippovSystem:
    """Averaged Filippov field of eq. (11)-(13) for the explicit Euler step ``dt``.

    f_orig(X (n,m), t, u) -> (n,m); surfaces: sequence of DiscontinuitySurface; dt: the step the
    field is used with (sets the local eq. (6) bands and the attraction gains C_i); eps: None (local
    eq. (6), see the module docstring) or (N,) fixed band widths; attraction_gain in (0, 1];
    on_singular: 'fallback' (eq. (8) sign rule for that column, counted in ``evaluate().singular``)
    or 'raise'; singular_tol: relative threshold on the smallest singular value of the eq. (11) matrix.
    """

    def __init__(self, f_orig, surfaces, dt, *, eps=None, attraction_gain=1.0, on_singular='fallback',
                 singular_tol=1e-12):
        self.f_orig = f_orig
        self.surfaces = tuple(surfaces)
        if not self.surfaces:
            raise ValueError('surfaces must hold at least one DiscontinuitySurface')
        for surface in self.surfaces:
            if not isinstance(surface, DiscontinuitySurface):
                raise ValueError(f'surfaces must be DiscontinuitySurface instances, got {type(surface).__name__}')
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be a finite positive step, got {dt!r}')
        self.dt = dt
        if eps is not None:
            eps = np.asarray(eps, dtype=float).reshape(-1)
            if eps.shape != (len(self.surfaces),) or not np.all(np.isfinite(eps)) or np.any(eps < 0):
                raise ValueError(f'eps must be {len(self.surfaces)} finite non-negative band widths, got {eps!r}')
        self.eps = eps
        attraction_gain = float(attraction_gain)
        if not (0.0 < attraction_gain <= 1.0):
            raise ValueError(f'attraction_gain must be in (0, 1], got {attraction_gain!r}')
        self.attraction_gain = attraction_gain
        if on_singular not in ('fallback', 'raise'):
            raise ValueError(f"on_singular must be 'fallback' or 'raise', got {on_singular!r}")
        self.on_singular = on_singular
        self.singular_tol = float(singular_tol)

    @property
    def num_surfaces(self):
        return len(self.surfaces)

    # -- checked calls of the user callables -------------------------------------------------------
    @staticmethod
    def _columns(X):
        X = np.asarray(X, dtype=float)
        squeeze = X.ndim == 1
        if squeeze:
            X = X[:, None]
        if X.ndim != 2 or X.shape[1] == 0:
            raise ValueError(f'state X must have shape (n,) or (n, m) with m >= 1, got {X.shape}')
        bad = ~np.all(np.isfinite(X), axis=0)
        if bad.any():
            raise ValueError(f'state X is not finite (NaN/Inf) in column(s) {np.flatnonzero(bad).tolist()}')
        return X, squeeze

    @staticmethod
    def _checked(value, shape, what):
        value = np.asarray(value, dtype=float)
        if value.shape != shape:
            raise ValueError(f'{what} returned shape {value.shape}, expected {shape}')
        if not np.all(np.isfinite(value)):
            raise ValueError(f'{what} returned NaN/Inf')
        return value

    def _surface_terms(self, X, t, u):
        n, m = X.shape
        sig = np.empty((self.num_surfaces, m))
        grad = np.empty((self.num_surfaces, n, m))
        jump = np.empty((self.num_surfaces, n, m))
        for i, surface in enumerate(self.surfaces):
            label = surface.name or f'surface {i}'
            sig[i] = self._checked(surface.sigma(X), (m,), f'{label} sigma')
            grad[i] = self._checked(surface.gradient(X), (n, m), f'{label} gradient')
            jump[i] = self._checked(surface.jump(X, t, u), (n, m), f'{label} jump')
        return sig, grad, jump

    def _base(self, X, t, u):
        return self._checked(self.f_orig(X, t, u), X.shape, 'f_orig')

    def _one_sided_eps(self, i, X, t, u, sig_i, grad_i, dt):
        """Eq. (6) at the projection of each column onto surface i: (m,)."""
        norm2 = _rowdot(grad_i, grad_i)
        if np.any(norm2 <= 0.0):
            raise ValueError(f'gradient of surface {i} vanishes at column(s) {np.flatnonzero(norm2 <= 0).tolist()}')
        Xs = X - grad_i * (sig_i / norm2)
        f_minus = self._base(Xs, t, u)
        jump_i = None
        for k, surface in enumerate(self.surfaces):
            jump_k = self._checked(surface.jump(Xs, t, u), X.shape, f'{surface.name or k} jump')
            if k == i:
                jump_i = jump_k
                continue
            sigma_k = self._checked(surface.sigma(Xs), (X.shape[1],), f'{surface.name or k} sigma')
            f_minus = f_minus + jump_k * ((np.sign(sigma_k) + 1.0) * 0.5)
        f_plus = f_minus + jump_i
        surface = self.surfaces[i]
        minus = np.abs(self._checked(surface.sigma(Xs + dt * f_minus), (X.shape[1],), 'sigma'))
        plus = np.abs(self._checked(surface.sigma(Xs + dt * f_plus), (X.shape[1],), 'sigma'))
        return np.maximum(minus, plus)

    # -- the averaged field ------------------------------------------------------------------------
    def evaluate(self, X, t=0.0, u=None):
        """Averaged field with its diagnostics; X (n,) or (n,m). See FieldEvaluation."""
        X, squeeze = self._columns(X)
        n, m = X.shape
        N = self.num_surfaces
        base = self._base(X, t, u)
        sig, grad, jump = self._surface_terms(X, t, u)
        if self.eps is not None:
            eps = np.repeat(self.eps[:, None], m, axis=1)
        else:
            eps = np.stack([self._one_sided_eps(i, X, t, u, sig[i], grad[i], self.dt) for i in range(N)])
        active = np.abs(sig) < eps
        mu = (np.sign(sig) + 1.0) * 0.5
        sliding = active.copy()
        singular = np.zeros(m, dtype=bool)
        A = _rowdot(grad[:, None], jump[None, :])               # (N, N, m): grad_i . Delta_j
        # Scale for the singularity test and for the identity rows of the inactive surfaces.
        scale = (np.sqrt(_rowdot(grad, grad)).max(axis=0) * np.sqrt(_rowdot(jump, jump)).max(axis=0))
        eye = np.eye(N)[:, :, None]
        # Each pass either ends or removes at least one surface from the sliding set: terminates.
        while sliding.any():
            f_tilde = base
            for k in range(N):
                f_tilde = f_tilde + jump[k] * np.where(sliding[k], 0.0, mu[k])
            b = _rowdot(grad, f_tilde[None])                      # (N, m)
            both = sliding[:, None, :] & sliding[None, :, :]
            M = np.where(both, A, eye * np.where(scale > 0, scale, 1.0))
            rhs = np.where(sliding, -b, 0.0)
            cols = np.flatnonzero(sliding.any(axis=0))
            Mc = np.moveaxis(M[:, :, cols], -1, 0)                # (k, N, N)
            smin = np.linalg.svd(Mc, compute_uv=False).min(axis=-1)
            bad = smin <= self.singular_tol * scale[cols]
            if bad.any():
                if self.on_singular == 'raise':
                    raise ValueError(f'eq. (11) system is singular at column(s) {cols[bad].tolist()} '
                                     '(jump tangential to its surface or zero)')
                singular[cols[bad]] = True
                sliding[:, cols[bad]] = False                    # eq. (8) sign rule there
                continue
            solution = np.linalg.solve(Mc, np.moveaxis(rhs[:, cols], -1, 0)[..., None])[..., 0].T
            mu_s = np.zeros_like(mu)
            mu_s[:, cols] = solution
            outside = sliding & ((mu_s < 0.0) | (mu_s > 1.0))
            mu = np.where(sliding, np.where(outside, (np.sign(mu_s) + 1.0) * 0.5, mu_s), mu)
            sliding = sliding & ~outside
            if not outside.any():
                break
        field = base
        for k in range(N):
            field = field + jump[k] * mu[k]
        norm2 = _rowdot(grad, grad)
        for k in range(N):
            if sliding[k].any():
                safe_norm2 = np.where(norm2[k] > 0, norm2[k], 1.0)
                gain = np.where(sliding[k], self.attraction_gain / (self.dt * safe_norm2), 0.0)
                field = field - grad[k] * (gain * sig[k])
        if squeeze:
            field = field[:, 0]
        return FieldEvaluation(field, mu, eps, active, sliding, singular)

    def field(self, X, t=0.0, u=None):
        """Averaged field of eq. (13): X (n,) or (n,m) -> same shape."""
        return self.evaluate(X, t, u).field

    def discontinuous_field(self, X, t=0.0, u=None):
        """The raw field of eq. (7)-(8) with mu = (sign(sigma) + 1)/2: what naive Euler with sign() uses."""
        X, squeeze = self._columns(X)
        field = self._base(X, t, u)
        sig, _, jump = self._surface_terms(X, t, u)
        for k in range(self.num_surfaces):
            field = field + jump[k] * ((np.sign(sig[k]) + 1.0) * 0.5)
        return field[:, 0] if squeeze else field

    def eps_max(self, dt, surface_points, t=0.0, u=None):
        """Global eq. (6): (N,) sup over the columns of surface_points (n, m) and both sides.

        Each column is first projected (one Newton step) onto each surface, so the points need only lie
        near the surfaces. ``dt`` may differ from the system's step (eq. (6) is linear in dt only for
        linear sigma, so it is evaluated afresh).
        """
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be a finite positive step, got {dt!r}')
        X, _ = self._columns(surface_points)
        sig, grad, _ = self._surface_terms(X, t, u)
        return np.array([self._one_sided_eps(i, X, t, u, sig[i], grad[i], dt).max()
                         for i in range(self.num_surfaces)])


def integrate_fixed_step(system, x0, t0, dt, steps, u=None):
    """Explicit Euler ``x[k+1] = x[k] + dt f(x[k], t[k], u(t[k]))``.

    system: a FilippovSystem (its averaged field; ``dt`` must equal ``system.dt``, the step its bands and
    attraction were built for) or any callable ``f(X, t, u)``, e.g. ``system.discontinuous_field`` for
    naive Euler with sign(). x0 (n,) or (n,m); u: None, a constant, or a callable u(t).
    Returns ``(t (steps+1,), x (steps+1, n) or (steps+1, n, m))``.
    """
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0.0):
        raise ValueError(f'dt must be a finite positive step, got {dt!r}')
    if isinstance(system, FilippovSystem):
        if not np.isclose(dt, system.dt, rtol=1e-12, atol=0.0):
            raise ValueError(f'dt={dt} differs from the step the system was built for (system.dt={system.dt})')
        field = system.field
    elif callable(system):
        field = system
    else:
        raise ValueError('system must be a FilippovSystem or a callable f(X, t, u)')
    steps = int(steps)
    if steps < 0:
        raise ValueError(f'steps must be >= 0, got {steps}')
    x = np.array(x0, dtype=float)
    if x.ndim not in (1, 2) or not np.all(np.isfinite(x)):
        raise ValueError(f'x0 must be a finite (n,) or (n, m) array, got shape {x.shape}')
    times = float(t0) + dt * np.arange(steps + 1)
    out = np.empty((steps + 1,) + x.shape)
    out[0] = x
    for k in range(steps):
        t = times[k]
        uk = u(t) if callable(u) else u
        x = x + dt * np.asarray(field(x, t, uk))
        out[k + 1] = x
    return times, out
