"""Bounds on state components, and the projection of a Gaussian estimate's mean onto them.

A filter's posterior ``N(m, P)`` can put its mean where the physics cannot be (a negative friction coefficient).
The receding-horizon estimators' answer, as in moving-horizon estimation, is to take as the estimate the most
probable point of the posterior that satisfies the bounds:

    minimise (x - m)^T P^-1 (x - m)   subject to   lower <= x <= upper   (componentwise; +-inf = unbounded)

a strictly convex quadratic program in the posterior's own metric. It is solved exactly here by a primal
active-set method that never forms ``P^-1``: with the components ``S`` held at their bounds ``b_S``, the
minimiser over the others is the Gaussian conditional mean

    x_F = m_F + P_FS P_SS^-1 (b_S - m_S),

and the KKT multipliers of the held components are ``nu = P_SS^-1 (b_S - m_S)`` (the gradient
``P^-1 (x - m)`` is zero on ``F`` and ``nu`` on ``S``): a lower bound is rightly held when ``nu_i >= 0``,
an upper one when ``nu_i <= 0``. Each iteration either adds the first bound a step toward the conditional mean
meets, or releases the held bound whose multiplier has the wrong sign; the objective falls strictly, so no
working set repeats and the method ends after finitely many steps (at most a few per bounded component in
practice).

The covariance is left as it is (a documented choice: the projection moves the mean only; see
:func:`project_mean`). Shapes: ``m`` (d,), ``P`` (d, d), bounds (d,).
"""
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve


@dataclass(frozen=True)
class Bounds:
    """Componentwise bounds ``lower <= x <= upper`` of a d-dimensional state (``-inf`` / ``inf`` = none)."""

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        lower = np.array(self.lower, dtype=float).reshape(-1)
        upper = np.array(self.upper, dtype=float).reshape(-1)
        if lower.shape != upper.shape:
            raise ValueError(f'lower and upper bounds differ in length: {lower.size} vs {upper.size}')
        if np.isnan(lower).any() or np.isnan(upper).any():
            raise ValueError('bounds must not be NaN (use -inf / inf for an unbounded component)')
        if (lower > upper).any():
            bad = int(np.argmax(lower > upper))
            raise ValueError(f'bound of component {bad}: lower {lower[bad]} > upper {upper[bad]}')
        lower.setflags(write=False)
        upper.setflags(write=False)
        object.__setattr__(self, 'lower', lower)
        object.__setattr__(self, 'upper', upper)

    @classmethod
    def on(cls, dimension: int, lower=None, upper=None) -> 'Bounds':
        """Bounds of a ``dimension``-vector from ``{index: value}`` maps (other components unbounded)."""
        lo = np.full(dimension, -np.inf)
        hi = np.full(dimension, np.inf)
        for index, value in dict(lower or {}).items():
            lo[index] = value
        for index, value in dict(upper or {}).items():
            hi[index] = value
        return cls(lo, hi)

    def tiled(self, blocks: int) -> 'Bounds':
        """The same bounds on each of ``blocks`` stacked states (a window): dimension ``blocks * d``."""
        return Bounds(np.tile(self.lower, blocks), np.tile(self.upper, blocks))

    @property
    def dimension(self) -> int:
        """The state dimension ``d`` the bounds apply to."""
        return self.lower.size

    def satisfied(self, x: np.ndarray, tol: float = 0.0) -> bool:
        """Whether ``x`` (d,) lies within the bounds, widened by ``tol`` on each side."""
        return bool(np.all(x >= self.lower - tol) and np.all(x <= self.upper + tol))


def project_mean(mean: np.ndarray, cov: np.ndarray, bounds: Bounds, max_iterations: int = 0) -> np.ndarray:
    """The bound-feasible point of ``N(mean, cov)`` nearest ``mean`` in the metric ``cov^-1``, shape (d,).

    ``mean`` is returned unchanged (the same values, a new array) when it satisfies the bounds, which costs one
    comparison. ``cov`` must be symmetric positive definite. ``max_iterations`` 0 means ``10 d + 10``; reaching
    it (it cannot, with exact arithmetic) raises ``ValueError`` rather than return a point that is not optimal.
    """
    m = np.asarray(mean, dtype=float).reshape(-1)
    d = m.size
    if bounds.dimension != d:
        raise ValueError(f'bounds have dimension {bounds.dimension}, the mean {d}')
    P = np.asarray(cov, dtype=float)
    if P.shape != (d, d):
        raise ValueError(f'covariance must be ({d}, {d}), got {P.shape}')
    lower, upper = bounds.lower, bounds.upper
    if np.all(m >= lower) and np.all(m <= upper):
        return m.copy()
    if not (np.isfinite(m).all() and np.isfinite(P).all()):
        raise ValueError('mean and covariance must be finite to be projected')

    x = np.clip(m, lower, upper)                       # a feasible start
    held = (x != m)                                    # the components clipped to a bound
    at_upper = held & (x == upper)
    limit = max_iterations or 10 * d + 10
    seen = set()                                       # working sets met so far
    for _ in range(limit):
        key = (held.tobytes(), at_upper.tobytes())
        if key in seen:
            # In exact arithmetic the objective falls strictly, so a working set never repeats. It does when a
            # multiplier's sign is rounding: a weakly active bound (multiplier ~ 0) released and met again at once,
            # or held components almost perfectly correlated (one parameter repeated over a window's blocks), whose
            # multipliers are noise. Any of those working sets is optimal to that precision, and x is feasible and
            # no worse than when the set was first met: stop there.
            return x
        seen.add(key)
        S = np.flatnonzero(held)
        F = np.flatnonzero(~held)
        candidate, nu = _working_set_minimiser(m, P, S, F, np.where(at_upper, upper, lower))
        # Step from x toward the subproblem's minimiser, as far as the free components' bounds allow.
        step = candidate - x
        ratio, blocking, blocking_upper = _blocking_bound(x, step, F, lower, upper)
        x = x + max(ratio, 0.0) * step
        if blocking >= 0:                              # a bound stopped the step: hold it
            x[blocking] = upper[blocking] if blocking_upper else lower[blocking]
            held[blocking] = True
            at_upper[blocking] = blocking_upper
            continue
        # At the subproblem's minimiser: optimal unless a held bound pulls the wrong way.
        wrong = np.where(at_upper[S], nu, -nu) if S.size else np.empty(0)
        if wrong.size == 0 or wrong.max() <= 1e-14 * (1.0 + np.abs(nu).max()):
            return x
        release = S[int(np.argmax(wrong))]
        held[release] = False
        at_upper[release] = False
    raise ValueError(f'bound projection did not converge in {limit} iterations')


def _working_set_minimiser(m, P, S, F, target):
    """The minimiser of the metric distance to ``m`` with the components ``S`` held at ``target[S]`` (the others,
    ``F``, free): the conditional mean of the free components, and the multipliers ``nu`` (|S|,) of the held ones."""
    candidate = m.copy()
    if not S.size:
        return candidate, np.empty(0)
    factor = cho_factor(P[np.ix_(S, S)], lower=True, check_finite=False)
    nu = cho_solve(factor, target[S] - m[S], check_finite=False)
    candidate[S] = target[S]
    candidate[F] = m[F] + P[np.ix_(F, S)] @ nu
    return candidate, nu


def _blocking_bound(x, step, F, lower, upper):
    """How far (ratio <= 1) ``x`` may step along ``step`` before a free component meets a bound: ``(ratio, the
    blocking component or -1, whether it meets its upper bound)``."""
    ratio, blocking, blocking_upper = 1.0, -1, False
    for i in F:
        if step[i] < 0 and np.isfinite(lower[i]):
            r = (lower[i] - x[i]) / step[i]
            if r < ratio:
                ratio, blocking, blocking_upper = r, i, False
        elif step[i] > 0 and np.isfinite(upper[i]):
            r = (upper[i] - x[i]) / step[i]
            if r < ratio:
                ratio, blocking, blocking_upper = r, i, True
    return ratio, blocking, blocking_upper
