"""Filippov vector field for N discontinuity surfaces (paper Section 2) and a fixed-step integrator.

A discontinuous field is written as (eq. 7-8)

    f(x, t) = f_orig(x, t) + sum_i Delta_i(x, t) mu_i(x),   mu_i = 1 if sigma_i > 0, 0 if sigma_i < 0,

``f_orig`` being the field where every sigma_i < 0 and ``Delta_i`` the jump across surface i. Explicit
Euler on this field chatters around a sliding surface with amplitude up to eps_max of eq. (6):
``eps_i = sup |sigma_i(x_s + f(x -> x_s) dt)|`` over the one-sided limits at points x_s of the surface.

``FilippovSystem.field`` evaluates the averaged field of eq. (11)-(13):

1. Active set S: surfaces on their sliding band ``|sigma_i| < eps_i``. Outside it mu_i is the sign rule
   ``(sign(sigma_i) + 1) / 2`` and enters ``f_tilde = f_orig + sum_{k not in S} Delta_k mu_k``.
2. Filippov's condition: a surface can hold the state only if the one-sided fields across it point
   toward it. With the other surfaces at any fixed weights the normal velocities on its two sides are
   ``v_- = grad(sigma_i) . f`` and ``v_+ = v_- + A_ii``, ``A_ii = grad(sigma_i) . Delta_i``; at the eq. (11)
   weight ``v_- = -A_ii mu_i`` and ``v_+ = A_ii (1 - mu_i)``, so with mu_i in [0, 1] both point toward the
   surface exactly when ``A_ii < 0`` (attraction). A surface of S with ``A_ii > 0`` repels (or, with
   mu_i outside [0, 1], is crossed): it never slides, and its column leaves the band with the one-sided
   field of the side it is on, ``mu_i = 1 if sigma_i > 0 else 0`` -- the exact field there. Exactly on a
   repelling surface (sigma_i = 0) every one-sided field is a Filippov solution; the sigma_i < 0 side
   (``f_orig``'s) is taken. Refinement over the paper, which would slide on a repelling surface too and
   hold the state there (an O(1) error that does not shrink with dt). A jump tangential to its surface
   (``|A_ii| <= singular_tol |grad| |Delta|``, e.g. a zero jump) allows no sliding mode on it: the
   singular case below. ("<= singular_tol ..." and "> 0" are relative to the largest |grad| |Delta|.)
3. Joint solve for mu of the attracting surfaces of S from the sliding condition grad(sigma_i) . f = 0,
   eq. (9): ``A mu_S = -b`` with ``A_ij = grad(sigma_i) . Delta_j`` and ``b_i = grad(sigma_i) . f_tilde``.
   NOTE the minus sign: eq. (11) as printed omits it; (9) gives mu = -A^{-1} b. (Check on the motor,
   sigma = omega: mu = (u + a0 + a1) / (2 (a0 + a1)), inside [0, 1] exactly when |u| <= a0 + a1, the
   stick condition; without the minus it would be negative for a stuck motor.)
4. Sign rule for mu_i outside [0, 1] (the set S'): ``mu_i = (sign(mu_i) + 1) / 2`` (eq. 13; eq. 12 as
   printed drops the ``+ 1``), i.e. 1 above the range and 0 below it: the state crosses that surface
   (for an attracting jump, mu_i > 1 means both one-sided fields point to sigma_i > 0).
   Refinement over the paper: the remaining surfaces are then solved again with the S' terms moved into
   f_tilde (the paper keeps the first joint solution, whose mu would still contain the crossed surface's
   meaningless value). For one surface, or when S' is empty, this is exactly the paper's rule.
5. Attraction back onto the sliding surfaces, jointly: the minimum-norm step onto the (linearised)
   intersection of the surfaces that slide, S* (attracting, mu in [0, 1]),
   ``- (gain / dt) g (g^T g)^{-1} sigma_{S*}`` with g the (n, |S*|) matrix of their gradients. For one
   surface this is eq. (13)'s ``- C_i sigma_i grad(sigma_i)^T`` with ``C_i = gain / (dt |grad sigma_i|^2)``;
   with several it differs: per-surface terms fight when gradients are not orthogonal (at 10 degrees
   apart they flip the sign of sigma every step and close in only x0.985 per step), the joint step
   does not. Why this scale: on the sliding set the averaged part keeps sigma constant, so one explicit
   Euler step of length dt changes sigma_{S*} by ``-gain * sigma_{S*}`` (to first order in the step):
   gain = 1 (default) puts linear surfaces exactly back on their intersection in one step (deadbeat;
   one Newton step for curved ones); gains in (0, 1) approach it monotonically; gains above 1 would
   overshoot to the other side (chattering again) and are rejected.

Band widths eps_i: by default eq. (6) is evaluated *locally* for every column: x_s is the Newton
projection ``x - sigma_i grad_i / |grad_i|^2`` of the column onto surface i, the one-sided fields there
use the sign rule for the other surfaces, and ``eps_i = max(|sigma_i(x_s + f_- dt)|, |sigma_i(x_s + f_+
dt)|)``. This covers non-autonomous inputs (the current u) and state-dependent jumps (e.g. friction
parameters carried in the state). A fixed (N,) band can be passed instead (``eps=``), and
``FilippovSystem.eps_max`` gives the global sup of eq. (6) over a set of surface points.

Vanishing gradients: the gradient is needed only inside the band (for mu, the attraction and the
projection). A column where grad(sigma_i) is zero (or too small for a finite projection) and that is
outside surface i's band simply takes the sign rule there -- e.g. the centre of a circle. Inside the
band it is an error. With a fixed band "inside" is ``|sigma_i| < eps_i``; with the local band, whose
eq. (6) width needs the projection, such a column counts as inside when one Euler step from the column
itself can change sigma_i by at least |sigma_i| (``|sigma_i(x + f_+- dt) - sigma_i(x)| >= |sigma_i(x)|``),
and always when sigma_i = 0 (a singular point of the surface).

Everything is vectorised over columns: states are (n, m), m columns (e.g. sigma points) at once; the
user callables take and return column arrays. Evaluating m columns together gives bit-for-bit the same
result as evaluating them one at a time (when the callables compute column by column too: ``K @ X``
rounds differently for one column than for several).

Bad input (all ``ValueError`` with a one-line reason naming the surface, e.g. ``surface 1 jump returned
NaN/Inf`` or the surface's ``name``): non-finite states or callable outputs, callables returning the
wrong shape, a surface gradient that vanishes inside its band, a field that overflows to Inf. A
singular eq. (11) system is by default handled by the documented fallback ``on_singular='fallback'``
(flagged in ``evaluate().singular``): an active surface whose jump is tangential to it (or zero) drops
to the eq. (8) sign rule (no sliding mode is possible on it, and for a zero jump mu does not matter),
and when the attracting surfaces of a column are jointly singular all of them do; ``on_singular='raise'``
raises instead. The result is never NaN or Inf.
"""
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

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
    sliding (N,m) active, attracting (grad_i . Delta_i < 0) and with mu in [0, 1]: the surfaces that hold
    the state (S \\ S' less the repelling ones); singular (m,) columns where the eq. (11) system was
    singular and the fallback was used.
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
    field is used with (sets the local eq. (6) bands and the attraction gain); eps: None (local
    eq. (6), see the module docstring) or (N,) fixed band widths; attraction_gain in (0, 1];
    on_singular: 'fallback' (eq. (8) sign rule for that column, counted in ``evaluate().singular``)
    or 'raise'; singular_tol >= 0: relative threshold on the smallest singular value of the eq. (11)
    matrix (and on A_ii for a repelling surface).
    """

    def __init__(self, f_orig, surfaces, dt, *, eps=None, attraction_gain=1.0, on_singular='fallback',
                 singular_tol=1e-12):
        if not callable(f_orig):
            raise ValueError(f'f_orig must be a callable f(X, t, u), got {type(f_orig).__name__}')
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
        singular_tol = float(singular_tol)
        if not (np.isfinite(singular_tol) and singular_tol >= 0.0):
            raise ValueError(f'singular_tol must be finite and >= 0, got {singular_tol!r}')
        self.singular_tol = singular_tol

    @property
    def num_surfaces(self):
        """The number of discontinuity surfaces."""
        return len(self.surfaces)

    def _label(self, i):
        """How messages name surface i: its ``name``, else ``surface i``."""
        return self.surfaces[i].name or f'surface {i}'

    # -- checked calls of the user callables -------------------------------------------------------
    @staticmethod
    def _columns(X):
        X = np.asarray(X, dtype=float)
        squeeze = X.ndim == 1
        if squeeze:
            X = X[:, None]
        if X.ndim != 2 or X.shape[0] == 0 or X.shape[1] == 0:
            raise ValueError(f'state X must have shape (n,) or (n, m) with n, m >= 1, got {X.shape}')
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

    def _sigma(self, i, X):
        return self._checked(self.surfaces[i].sigma(X), (X.shape[1],), f'{self._label(i)} sigma')

    def _jump(self, i, X, t, u):
        return self._checked(self.surfaces[i].jump(X, t, u), X.shape, f'{self._label(i)} jump')

    def _surface_terms(self, X, t, u):
        n, m = X.shape
        sig = np.empty((self.num_surfaces, m))
        grad = np.empty((self.num_surfaces, n, m))
        jump = np.empty((self.num_surfaces, n, m))
        for i, surface in enumerate(self.surfaces):
            sig[i] = self._sigma(i, X)
            grad[i] = self._checked(surface.gradient(X), (n, m), f'{self._label(i)} gradient')
            jump[i] = self._jump(i, X, t, u)
        return sig, grad, jump

    def _base(self, X, t, u):
        return self._checked(self.f_orig(X, t, u), X.shape, 'f_orig')

    @staticmethod
    def _norm2(grad):
        with np.errstate(over='ignore'):
            return _rowdot(grad, grad)

    @staticmethod
    def _usable(norm2):
        """Columns whose gradient can be used: |grad|^2 finite and > 0 (m,)."""
        return np.isfinite(norm2) & (norm2 > 0.0)

    def _projection(self, X, sig_i, grad_i, norm2):
        """Newton projection of the columns onto surface i: (Xs (n,m), projected (m,)); columns that
        cannot be projected (vanishing gradient, non-finite step) are left where they are."""
        usable = self._usable(norm2)
        with np.errstate(over='ignore', invalid='ignore'):
            Xs = X - grad_i * (sig_i / np.where(usable, norm2, 1.0))
        projected = usable & np.all(np.isfinite(Xs), axis=0)
        if not projected.all():
            Xs = np.where(projected, Xs, X)
        return Xs, projected

    def _one_sided_eps(self, i, X, t, u, sig_i, grad_i, norm2_i, dt):
        """Eq. (6) at the projection of each column onto surface i: ((m,), projected (m,)).

        At a column that cannot be projected: the change of sigma_i in one step from the column itself.
        """
        Xs, projected = self._projection(X, sig_i, grad_i, norm2_i)
        f_minus = self._base(Xs, t, u)
        jump_i = None
        for k in range(self.num_surfaces):
            jump_k = self._jump(k, Xs, t, u)
            if k == i:
                jump_i = jump_k
                continue
            f_minus = f_minus + jump_k * ((np.sign(self._sigma(k, Xs)) + 1.0) * 0.5)
        f_plus = f_minus + jump_i
        with np.errstate(over='ignore'):
            after_minus, after_plus = Xs + dt * f_minus, Xs + dt * f_plus
        if not (np.all(np.isfinite(after_minus)) and np.all(np.isfinite(after_plus))):
            raise ValueError(f'one Euler step of dt={dt:g} from the projection onto {self._label(i)} overflows')
        ref = np.where(projected, 0.0, sig_i)
        minus = np.abs(self._sigma(i, after_minus) - ref)
        plus = np.abs(self._sigma(i, after_plus) - ref)
        return np.maximum(minus, plus), projected

    def _vanishing_gradient_error(self, i, columns, norm2, where='inside its band'):
        zero = [int(j) for j in columns if norm2[j] == 0.0]
        if zero:
            return ValueError(f'gradient of {self._label(i)} vanishes at column(s) {zero} {where}')
        return ValueError(f'gradient of {self._label(i)} is too small or too large to project onto the '
                          f'surface at column(s) {[int(j) for j in columns]} {where}')

    # -- the averaged field ------------------------------------------------------------------------
    def evaluate(self, X, t=0.0, u=None):
        """Averaged field with its diagnostics; X (n,) or (n,m). See FieldEvaluation."""
        X, squeeze = self._columns(X)
        m = X.shape[1]
        base = self._base(X, t, u)
        sig, grad, jump = self._surface_terms(X, t, u)
        norm2 = self._norm2(grad)                                 # (N, m)
        eps = self._band_widths(X, t, u, sig, grad, norm2)
        active = np.abs(sig) < eps
        with np.errstate(over='ignore', invalid='ignore'):
            A = _rowdot(grad[:, None], jump[None, :])           # (N, N, m): grad_i . Delta_j
            # Scale for the singularity and repulsion tests and for the identity rows of the other surfaces.
            scale = np.sqrt(norm2).max(axis=0) * np.sqrt(self._norm2(jump)).max(axis=0)
        if active.any():
            self._check_finite(active.any(axis=0), (A, scale[None]), 'eq. (11) system')
        scale = np.where(np.isfinite(scale), scale, 0.0)          # (used only where active, and finite there)
        mu, sliding, singular = self._sliding_candidates(sig, active, A, scale)
        mu, sliding = self._solve_sliding(base, grad, jump, A, scale, mu, sliding, singular)
        with np.errstate(over='ignore', invalid='ignore'):
            field = base
            for k in range(self.num_surfaces):
                field = field + jump[k] * mu[k]
            if sliding.any():
                field = field - self._attraction(sig, grad, norm2, sliding)
        self._check_finite(np.ones(m, dtype=bool), (field,), 'averaged field')
        if squeeze:
            field = field[:, 0]
        return FieldEvaluation(field, mu, eps, active, sliding, singular)

    def _band_widths(self, X, t, u, sig, grad, norm2):
        """Each surface's band half-width eps per column (N, m): the fixed ``eps``, or the one-sided eq. (6)
        bound (0 where the gradient is unusable off the band). A column inside a band whose gradient cannot
        be projected onto is an error."""
        N, m = sig.shape
        if self.eps is not None:
            eps = np.repeat(self.eps[:, None], m, axis=1)
            needed = ~self._usable(norm2) & (np.abs(sig) < eps)
        else:
            eps, usable = np.empty((N, m)), np.empty((N, m), dtype=bool)
            for i in range(N):
                eps[i], usable[i] = self._one_sided_eps(i, X, t, u, sig[i], grad[i], norm2[i], self.dt)
            needed = ~usable & ((np.abs(sig) <= eps) | (sig == 0.0))
            eps = np.where(usable, eps, 0.0)                      # off the band there (when not an error)
        for i in range(N):
            if needed[i].any():
                raise self._vanishing_gradient_error(i, np.flatnonzero(needed[i]), norm2[i])
        return eps

    def _sliding_candidates(self, sig, active, A, scale):
        """Step 2 of the field: (mu by the sign rule, the active surfaces that may slide, singular columns).

        Only attracting surfaces, grad_i . Delta_i < 0, can slide. A repelling one (> 0) takes its own side's
        field; a tangential one (0 to rounding) allows no sliding mode: eq. (8), as singular."""
        mu = (np.sign(sig) + 1.0) * 0.5
        singular = np.zeros(sig.shape[1], dtype=bool)
        diagonal = np.einsum('iim->im', A)
        tol = self.singular_tol * scale
        repelling = active & (diagonal > tol)
        tangential = active & (np.abs(diagonal) <= tol)
        if repelling.any():
            mu = np.where(repelling, (sig > 0.0).astype(float), mu)
        if tangential.any():
            columns = np.flatnonzero(tangential.any(axis=0))
            if self.on_singular == 'raise':
                raise ValueError(f'eq. (11) system is singular at column(s) {columns.tolist()} '
                                 '(jump tangential to its surface or zero)')
            singular[columns] = True
        return mu, active & ~repelling & ~tangential, singular

    def _solve_sliding(self, base, grad, jump, A, scale, mu, sliding, singular):
        """Eq. (11) over each column's sliding set: (mu, the surfaces that stay sliding). A solution outside
        [0, 1] takes that surface off the set (sign rule) and the rest is solved again; a singular system
        falls back to eq. (8) in its column (``singular`` marked in place) unless ``on_singular`` raises."""
        N = self.num_surfaces
        eye = np.eye(N)[:, :, None]
        # Each pass either ends or removes at least one surface from the sliding set: terminates.
        while sliding.any():
            f_tilde = base
            for k in range(N):
                f_tilde = f_tilde + jump[k] * np.where(sliding[k], 0.0, mu[k])
            with np.errstate(over='ignore', invalid='ignore'):
                b = _rowdot(grad, f_tilde[None])                  # (N, m)
            cols = np.flatnonzero(sliding.any(axis=0))
            self._check_finite(sliding.any(axis=0), (b,), 'eq. (11) right-hand side')
            both = sliding[:, None, :] & sliding[None, :, :]
            M = np.where(both, A, eye * np.where(scale > 0, scale, 1.0))
            rhs = np.where(sliding, -b, 0.0)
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
        return mu, sliding

    def _attraction(self, sig, grad, norm2, sliding):
        """(gain / dt) g (g^T g)^{-1} sigma over each column's sliding set: (n, m).

        One surface: grad * sigma / |grad|^2. Several: the weights lambda solve the Gram system
        (g^T g) lambda = sigma_S; the rows of the surfaces not sliding in a column are identity rows.
        """
        N = sliding.shape[0]
        gain = self.attraction_gain / self.dt
        if N == 1:
            lam = np.where(sliding, sig / np.where(sliding, norm2, 1.0), 0.0)
        else:
            lam = np.zeros_like(sig)
            cols = np.flatnonzero(sliding.any(axis=0))
            gram = _rowdot(grad[:, None, :, cols], grad[None, :, :, cols])        # (N, N, k)
            both = sliding[:, None, cols] & sliding[None, :, cols]
            unit = np.where(sliding[:, cols], norm2[:, cols], 0.0).max(axis=0)  # > 0 (usable gradients)
            gram = np.where(both, gram, np.eye(N)[:, :, None] * unit)
            rhs = np.where(sliding[:, cols], sig[:, cols], 0.0)
            bad = ~np.isfinite(gram).all(axis=(0, 1))
            if bad.any():
                raise ValueError(f'attraction (Gram) system overflows (Inf/NaN from finite input) at column(s) '
                                 f'{cols[bad].tolist()}: the state or the fields are too large')
            gram = np.moveaxis(gram, -1, 0)                                        # (k, N, N)
            try:   # (LAPACK per matrix: the same digits whatever the number of columns)
                lam[:, cols] = np.linalg.solve(gram, rhs.T[..., None])[..., 0].T
            except np.linalg.LinAlgError:   # gradients dependent to rounding: least squares, column by column
                for c, j in enumerate(cols):
                    lam[:, j] = np.linalg.lstsq(gram[c], rhs[:, c], rcond=None)[0]
        correction = grad[0] * (lam[0] * gain)
        for k in range(1, N):
            correction = correction + grad[k] * (lam[k] * gain)
        return correction

    @staticmethod
    def _check_finite(columns, arrays, what):
        """Raise when any of the arrays (last axis: columns) is non-finite in the selected columns."""
        bad = np.zeros_like(columns)
        for a in arrays:
            bad |= ~np.isfinite(a).reshape(-1, a.shape[-1]).all(axis=0)
        bad &= columns
        if bad.any():
            raise ValueError(f'{what} overflows (Inf/NaN from finite input) at column(s) '
                             f'{np.flatnonzero(bad).tolist()}: the state or the fields are too large')

    def field(self, X, t=0.0, u=None):
        """Averaged field of eq. (13): X (n,) or (n,m) -> same shape."""
        return self.evaluate(X, t, u).field

    def discontinuous_field(self, X, t=0.0, u=None):
        """The raw field of eq. (7)-(8) with mu = (sign(sigma) + 1)/2: what naive Euler with sign() uses."""
        X, squeeze = self._columns(X)
        field = self._base(X, t, u)
        sig, _, jump = self._surface_terms(X, t, u)
        with np.errstate(over='ignore', invalid='ignore'):
            for k in range(self.num_surfaces):
                field = field + jump[k] * ((np.sign(sig[k]) + 1.0) * 0.5)
        self._check_finite(np.ones(X.shape[1], dtype=bool), (field,), 'discontinuous field')
        return field[:, 0] if squeeze else field

    def eps_max(self, dt, surface_points, t=0.0, u=None):
        """Global eq. (6): (N,) sup over the columns of surface_points (n, m) and both sides.

        Each column is first projected (one Newton step) onto each surface, so the points need only lie
        near the surfaces (and the gradients must not vanish there). ``dt`` may differ from the
        system's step (eq. (6) is linear in dt only for linear sigma, so it is evaluated afresh).
        """
        dt = float(dt)
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be a finite positive step, got {dt!r}')
        X, _ = self._columns(surface_points)
        sig, grad, _ = self._surface_terms(X, t, u)
        out = np.empty(self.num_surfaces)
        norm2 = self._norm2(grad)
        for i in range(self.num_surfaces):
            eps, projected = self._one_sided_eps(i, X, t, u, sig[i], grad[i], norm2[i], dt)
            if not projected.all():
                raise self._vanishing_gradient_error(i, np.flatnonzero(~projected), norm2[i],
                                                    'of the surface points')
            out[i] = eps.max()
        return out


def integrate_fixed_step(system, x0, t0, dt, steps, u=None):
    """Explicit Euler ``x[k+1] = x[k] + dt f(x[k], t[k], u(t[k]))``.

    system: a FilippovSystem (its averaged field; ``dt`` must equal ``system.dt``, the step its bands and
    attraction were built for) or any callable ``f(X, t, u)``, e.g. ``system.discontinuous_field`` for
    naive Euler with sign(). x0 (n,) or (n,m); u: None, a constant, or a callable u(t).
    Returns ``(t (steps+1,), x (steps+1, n) or (steps+1, n, m))``.
    Raises ValueError when the field returns the wrong shape or NaN/Inf, or the state overflows, naming
    the step: a plain callable is checked like the FilippovSystem checks its callables.
    """
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0.0):
        raise ValueError(f'dt must be a finite positive step, got {dt!r}')
    t0 = float(t0)
    if not np.isfinite(t0):
        raise ValueError(f't0 must be finite, got {t0!r}')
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
    if x.ndim not in (1, 2) or x.size == 0:
        raise ValueError(f'x0 must have shape (n,) or (n, m) with n, m >= 1, got {x.shape}')
    if not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x)).tolist()
        raise ValueError(f'x0 is not finite (NaN/Inf) at entries {bad[:10]}{" ..." if len(bad) > 10 else ""}')
    times = t0 + dt * np.arange(steps + 1)
    out = np.empty((steps + 1,) + x.shape)
    out[0] = x
    for k in range(steps):
        t = times[k]
        uk = u(t) if callable(u) else u
        f = np.asarray(field(x, t, uk), dtype=float)
        if f.shape != x.shape:
            raise ValueError(f'field returned shape {f.shape} at step {k} (t={t:g}), expected {x.shape}')
        if not np.all(np.isfinite(f)):
            raise ValueError(f'field returned NaN/Inf at step {k} (t={t:g})')
        with np.errstate(over='ignore', invalid='ignore'):
            x = x + dt * f
        if not np.all(np.isfinite(x)):
            raise ValueError(f'state overflowed at step {k} (t={t:g}): |x + dt f| exceeds the float range')
        out[k + 1] = x
    return times, out
