"""What the UKF and the RUKF share: model and noise arguments, input checks, state, batch filtering.

Model: ``x[k] = fx(x[k-1], u) + v``, ``v ~ N(0, Q + dQ)``; ``y[k] = hx(x[k]) + w``,
``w ~ N(0, R)``, with ``fx(X (n, m), u) -> (n, m)`` and ``hx(X (n, m)) -> (p, m)`` vectorised over the
columns (sigma points). A linear measurement ``y[k] = H x[k] + w`` may be given as ``measurement_matrix=H``
(p, n) instead of ``hx``: the unscented transform reproduces a linear map exactly, so the measurement update
is then computed in closed form (P_xy = P H^T, P_yy = H P H^T + R, no sigma points, no ``hx`` call),
identical to the unscented update up to rounding (a predicted covariance that lost definiteness is then
repaired at the next step's factorisation instead of before the update). ``step(y, u, Q)`` consumes the
measurement ``y`` of sample k; ``u`` (and ``Q``) belong to the transition from sample k-1 to sample k, so
the first step predicts from ``(x0, P0)``.

Bounds (optional ``bounds=``, a :class:`~rukf_ros.estimation.constraints.Bounds` of dimension n): each filter
publishes a mean inside them, the most probable bound-feasible point of its posterior
(:func:`~rukf_ros.estimation.constraints.project_mean`); how each filter applies them is in its class. The
covariance is left as it is (the projection moves the mean only). Without bounds (``None``) nothing is
computed for them and the filters are exactly as without the option.

One step, one frame (:meth:`UnscentedFilterBase.step`): the base checks the arguments, calls the filter's
``_step_impl`` -- the only part that differs between the filters, and which changes nothing on ``self`` but the
repair count -- and then makes the filtered covariance publishable and commits the step. A step that raises
therefore leaves the filter's state as it was.
"""
import math
from typing import Any, NamedTuple

import numpy as np
from scipy.linalg import lapack

from . import validation
from .constraints import Bounds, project_mean
from .gaussian import FilterResult, GaussianEstimate
from .linalg import NonFiniteEstimate, repair_covariance, solve_lower, symmetrise
from .sigma_points import MerweScaledSigmaPoints

#: The NIS above which a measurement is refused even without ``nis_gate``: an innovation of more than 1e15
#: standard deviations of its prediction, about where float64 stops resolving the prediction's spread at the
#: measurement's magnitude (and where NIS itself soon overflows); absorbing it would move the state by as much.
REPRESENTABLE_NIS = 1e30


class OutlierRejected(ValueError):
    """A measurement refused by the NIS gate (``nis_gate``), or one whose NIS exceeds ``REPRESENTABLE_NIS`` (no
    gate needed); the filter's state is unchanged."""


class StepUpdate(NamedTuple):
    """What a filter's ``_step_impl`` computed, for :meth:`UnscentedFilterBase.step` to commit: the filtered
    ``mean`` (n,) and covariance ``cov`` (n, n) (not yet symmetrised), the newest measurement's ``nis`` and
    ``innovation`` (p,), and ``window``: the filter's own state after the step (None for the UKF), handed to its
    ``_commit_window``."""

    mean: np.ndarray
    cov: np.ndarray
    nis: float
    innovation: np.ndarray
    window: Any = None


class UnscentedFilterBase:
    """Common state, checks and the step frame; each filter implements ``_step_impl``."""

    #: Attributes holding reusable work arrays with views into them (rebuilt, not copied, by copy and pickle:
    #: numpy copies a view as an array of its own, which would cut the view from the matrix it belongs to).
    _SCRATCH: tuple[str, ...] = ()

    def __getstate__(self):
        return {name: value for name, value in self.__dict__.items() if name not in self._SCRATCH}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._allocate_scratch()

    def _allocate_scratch(self) -> None:
        """(Re)build the attributes named in ``_SCRATCH``; nothing in this class."""

    def __init__(self, *, fx, hx=None, measurement_matrix=None, Q, R, x0, P0, alpha=1.0, beta=2.0, kappa=0.0,
                 dQ=None, u_shape=None, nis_gate=None, bounds=None):
        if not callable(fx):
            raise ValueError(f'fx must be callable fx(X (n, m), u) -> (n, m), got {type(fx).__name__}')
        if (hx is None) == (measurement_matrix is None):
            raise ValueError('give exactly one of hx (a measurement function) and measurement_matrix '
                             '(a linear measurement H, (p, n))')
        if hx is not None and not callable(hx):
            raise ValueError(f'hx must be callable hx(X (n, m)) -> (p, m), got {type(hx).__name__}')
        self._fx, self._hx = fx, hx
        x0 = validation.finite_vector('x0', x0)
        n = x0.shape[0]
        p = 1 if np.ndim(R) == 0 else np.shape(R)[0]  # p is read from R; a scalar R means p = 1
        if p < 1:
            raise ValueError(f'R must be a (p, p) matrix with p >= 1, got shape {np.shape(R)}')
        self.n, self.p = n, p
        # H (p, n) of a linear measurement (closed-form update), or None when hx is used.
        self._H = None if measurement_matrix is None else validation.matrix(
            'measurement_matrix', measurement_matrix, (p, n), size_from=f'(p, n) from R (p = {p}) and x0 (n = {n})')
        # When H just picks states (rows of the identity), the states it picks, H x = x[picked], and an index
        # for them (a slice when p = 1, so that selecting is a view); else None.
        self._picked_states = None if self._H is None else _picked_states(self._H)
        picked = self._picked_states
        self._measured = (None if picked is None
                          else slice(int(picked[0]), int(picked[0]) + 1) if p == 1 else picked)
        self._x0 = x0
        self._P0 = validation.covariance('P0', P0, n, definite=True, size_from=f'x0 (n = {n})')
        self._R = validation.covariance('R', R, p, definite=True)
        self._Q = validation.covariance('Q', Q, n, definite=False, size_from=f'x0 (n = {n})')
        self._dQ = (np.zeros((n, n)) if dQ is None
                    else validation.covariance('dQ', dQ, n, definite=False, size_from=f'x0 (n = {n})'))
        self._Q_total = self._Q + self._dQ
        self._checked_step_Q = None          # (the last read-only per-step Q checked, Q + dQ): _process_cov
        alpha = validation.finite_real('alpha', alpha, 0.0, strict=True)
        beta = validation.finite_real('beta', beta)
        kappa = validation.finite_real('kappa', kappa)
        if n + kappa <= 0:
            raise ValueError(f'kappa must be > -n = {-n}, got {kappa!r}')
        self.alpha, self.beta, self.kappa = alpha, beta, kappa
        # Optional declared shape of a numeric u (u is otherwise opaque and only checked for finiteness).
        self._u_shape = None if u_shape is None else tuple(int(d) for d in np.atleast_1d(u_shape))
        # Optional outlier gate: a measurement whose NIS exceeds it is rejected (ValueError, state unchanged).
        self.nis_gate = None if nis_gate is None else validation.finite_real('nis_gate', nis_gate, 0.0, strict=True)
        self._points = MerweScaledSigmaPoints(n, alpha, beta, kappa)
        if bounds is not None and not isinstance(bounds, Bounds):
            raise ValueError(f'bounds must be a Bounds (rukf_ros.estimation.constraints) or None, '
                             f'got {type(bounds).__name__}')
        if bounds is not None and bounds.dimension != n:
            raise ValueError(f'bounds must have the state dimension n = {n}, got {bounds.dimension}')
        self.bounds = bounds
        # Per window length L (1..horizon; the UKF uses L = 1 only): the bounds tiled over L blocks, and the
        # columns (n, 1) of the bounds for clipping sigma points. Built once: a step only compares.
        self._tiled_bounds = {}
        self._bound_columns = None if bounds is None else (bounds.lower[:, None], bounds.upper[:, None])
        # Typical variance: keeps the eigenvalue floor of a repair meaningful even for a zero matrix.
        self._reference_variance = float(np.mean(np.diagonal(self._P0)))
        self.repair_count = 0
        self._set_state(self._x0, self._P0)

    # ---- state ---------------------------------------------------------------------------------------
    @property
    def mean(self) -> np.ndarray:
        """Current filtered mean (n,) (read-only)."""
        return self._mean

    @property
    def cov(self) -> np.ndarray:
        """Current filtered covariance (n, n) (read-only)."""
        return self._cov

    @property
    def estimate(self) -> GaussianEstimate:
        """Current filtered estimate."""
        return GaussianEstimate(self._mean, self._cov)

    def reset(self, x0=None, P0=None) -> None:
        """Restart from ``(x0, P0)`` (default: the constructor's); forgets all measurements.

        ``repair_count`` is cumulative over the filter's life and is not reset.
        """
        mean = self._x0 if x0 is None else validation.finite_vector('x0', x0, self.n)
        cov = self._P0 if P0 is None else validation.covariance('P0', P0, self.n, definite=True)
        self._set_state(mean, cov)

    def set_noise(self, *, Q=None, R=None, dQ=None) -> None:
        """Replace the process covariance ``Q`` (n, n), the extra ``dQ`` (n, n) and/or the measurement
        covariance ``R`` (p, p) from the next step on, validated as in the constructor. The filter's state
        (estimate, window, counters) is kept: nothing already computed is redone with the new values."""
        new_Q = self._Q if Q is None else validation.covariance('Q', Q, self.n, definite=False)
        new_dQ = self._dQ if dQ is None else validation.covariance('dQ', dQ, self.n, definite=False)
        new_R = self._R if R is None else validation.covariance('R', R, self.p, definite=True)
        self._Q, self._dQ, self._R = new_Q, new_dQ, new_R
        self._Q_total = new_Q + new_dQ
        self._checked_step_Q = None          # its Q + dQ holds the old dQ
        self._noise_changed()

    def _noise_changed(self) -> None:
        """Hook: rebuild whatever a subclass derived from ``_R`` (the base needs nothing)."""

    def _set_state(self, mean, cov) -> None:
        self._commit(np.array(mean, dtype=float), np.array(cov, dtype=float), math.nan, np.full(self.p, math.nan))

    def _commit(self, mean, cov, nis, innovation) -> None:
        mean.flags.writeable = False
        cov.flags.writeable = False
        self._mean, self._cov = mean, cov
        self.last_nis = nis
        self.last_innovation = innovation

    def _window_bounds(self, length: int) -> Bounds:
        """``self.bounds`` tiled over ``length`` blocks (cached)."""
        tiled = self._tiled_bounds.get(length)
        if tiled is None:
            tiled = self.bounds if length == 1 else self.bounds.tiled(length)
            self._tiled_bounds[length] = tiled
        return tiled

    def _project(self, mean: np.ndarray, cov: np.ndarray, bounds: Bounds) -> np.ndarray:
        """``mean`` (d,) projected onto ``bounds`` in the metric ``cov^-1`` (d, d), then clipped onto them (a
        rounding-sized move). A ``cov`` the projection cannot factor (no longer positive definite after
        rounding) is repaired and counted, as elsewhere."""
        try:
            projected = project_mean(mean, cov, bounds)
        except np.linalg.LinAlgError:
            repaired, _ = repair_covariance(cov, self._reference_variance)
            self.repair_count += 1
            projected = project_mean(mean, repaired, bounds)
        # A free component the conditional mean puts on a bound can land a rounding error outside it.
        return np.minimum(np.maximum(projected, bounds.lower, out=projected), bounds.upper, out=projected)

    # ---- checks used on every step -------------------------------------------------------------------
    def _measurement(self, y) -> np.ndarray:
        if type(y) is np.ndarray and y.shape == (self.p,) and y.dtype == np.float64:
            if not validation.all_finite(y):
                raise ValueError('y contains NaN or Inf')
            return y
        return validation.finite_vector('y', y, self.p)

    def _check_input(self, u) -> None:
        if u is None and self._u_shape is None:
            return
        if self._u_shape is None:  # the common cases, kept cheap: a float or a tuple of floats
            if isinstance(u, float):
                if not math.isfinite(u):
                    raise ValueError('u contains NaN or Inf')
                return
            if type(u) is tuple and all(isinstance(v, float) for v in u):
                if not all(map(math.isfinite, u)):
                    raise ValueError('u contains NaN or Inf')
                return
        validation.finite_input('u', u, self._u_shape)

    def _linear_measurement(self, mean_pred, cov_pred):
        """``(y_pred (p,), P_yx (p, n), P_yy (p, p))`` of the linear measurement ``H`` (``measurement_matrix``) at the
        prediction ``N(mean_pred, cov_pred)``: closed form, what sigma points would give exactly; an ``H`` of identity
        rows picks states by indexing (the same products)."""
        if self._measured is None:
            H = self._H
            cov_yx = H @ cov_pred                                         # P_yx = H P
            return H @ mean_pred, cov_yx, cov_yx @ H.T + self._R          # H P H^T + R
        picked = self._measured
        cov_yx = cov_pred[picked]
        return mean_pred[picked], cov_yx, cov_yx[:, picked] + self._R

    def _gain_update(self, mean_pred, cov_pred, y, y_pred, cov_yx, cov_yy):
        """The Kalman update of ``N(mean_pred, cov_pred)`` by ``y`` given the predicted measurement moments;
        ``(mean (n,), cov (n, n), nis, innovation (p,))``, the NIS gated (``_gate``) before anything is returned.

        One triangular solve gives both the gain root ``L_yy^-1 P_yx`` (p, n) and ``L_yy^-1 e`` (p,).
        """
        _, factor_yy = self._factor(cov_yy)
        innovation = y - y_pred
        solved = solve_lower(factor_yy, np.concatenate((cov_yx, innovation[:, None]), axis=1))
        gain_root, white_innovation = solved[:, :-1], solved[:, -1]
        nis = float(white_innovation @ white_innovation)
        self._gate(nis)
        mean = mean_pred + gain_root.T @ white_innovation
        cov = cov_pred - gain_root.T @ gain_root                          # P - K P_yy K^T
        return mean, cov, nis, innovation

    def _gate(self, nis: float) -> None:
        if self.nis_gate is not None and not nis <= self.nis_gate:
            raise OutlierRejected(f'y rejected as an outlier: NIS {nis:.3g} exceeds nis_gate {self.nis_gate:g}')
        if not nis <= REPRESENTABLE_NIS:
            raise OutlierRejected(f'y rejected: NIS {nis:.3g} is beyond what the covariance can represent '
                                  f'(> {REPRESENTABLE_NIS:g}, an innovation of more than 1e15 standard deviations)')

    def _process_cov(self, Q) -> np.ndarray:
        """The step's process covariance: the constructor's ``Q + dQ``, or the given ``Q`` checked
        (``validation.step_covariance``: the constructor's rule) plus ``dQ``. A read-only array that owns its
        data cannot change, so the last one checked is remembered and trusted again (an estimator passing
        one cached Q(dt) per interval pays the check once)."""
        if Q is None:
            return self._Q_total
        checked = self._checked_step_Q
        if checked is not None and checked[0] is Q:
            return checked[1]
        total = validation.step_covariance('Q', Q, self.n) + self._dQ
        if type(Q) is np.ndarray and not Q.flags.writeable and Q.base is None:
            self._checked_step_Q = (Q, total)
        return total

    def _publishable(self, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """The filtered covariance (n, n) as it may be published: positive definite, tested by its Cholesky
        factorisation; one that rounding left indefinite (a very wide prior against a small R) is repaired and
        counted here, so no published covariance is indefinite. A non-finite ``mean`` or ``cov`` refuses the
        step (``NonFiniteEstimate``, a ValueError; state unchanged)."""
        if not validation.all_finite(mean):
            raise NonFiniteEstimate('the updated mean is not finite; the step is refused')
        return self._factor(cov)[0]

    def _factor(self, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lower Cholesky factor of ``cov``; repairs (and counts) a matrix that is not positive definite.

        Returns ``(cov_used, factor)``: ``cov_used`` is ``cov`` itself unless it had to be repaired.
        """
        factor, info = lapack.dpotrf(cov, lower=1, clean=1)  # inlined cholesky_lower: hot path
        if info == 0:
            return cov, factor
        self.repair_count += 1
        return repair_covariance(cov, self._reference_variance)

    def _propagate(self, points: np.ndarray, u) -> np.ndarray:
        images = self._fx(points, u)
        if not isinstance(images, np.ndarray) or images.shape != points.shape:
            raise ValueError(f'fx must return an array of shape {points.shape}, got {np.shape(images)}')
        if not validation.all_finite(images):
            raise ValueError('fx returned NaN or Inf')
        return images

    def _observe(self, points: np.ndarray) -> np.ndarray:
        images = self._hx(points)
        want = (self.p, points.shape[1])
        if not isinstance(images, np.ndarray) or images.shape != want:
            raise ValueError(f'hx must return an array of shape {want}, got {np.shape(images)}')
        if not validation.all_finite(images):
            raise ValueError('hx returned NaN or Inf')
        return images

    # ---- the step frame ------------------------------------------------------------------------------
    def step(self, y, u=None, Q=None) -> GaussianEstimate:
        """Consume the measurement ``y`` (p,) of the next sample; ``u`` drives the transition to it and
        ``Q`` (n, n), if given, replaces the constructor's Q for it (dQ is still added).

        Returns the filtered estimate (for the window filters: the newest window block); also sets
        ``last_innovation`` (p,) and ``last_nis`` (what innovation each filter reports is in its class).
        Raises ``ValueError`` (state unchanged) on bad input or non-finite model output.
        """
        y = self._measurement(y)
        self._check_input(u)
        update = self._step_impl(y, u, self._process_cov(Q))
        cov = self._publishable(update.mean, symmetrise(update.cov))
        mean = self._constrained(update.mean, cov)
        self._commit(mean, cov, update.nis, update.innovation)
        self._commit_window(update.window)
        return GaussianEstimate(self._mean, self._cov)

    def _step_impl(self, y: np.ndarray, u, process_cov: np.ndarray) -> StepUpdate:  # pragma: no cover - abstract
        """One step on checked arguments (``process_cov`` is the step's Q + dQ). Changes nothing on ``self`` but
        ``repair_count``: the frame commits what it returns."""
        raise NotImplementedError

    def _constrained(self, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """Hook: the published mean given the publishable ``cov``; the window filters project inside
        ``_step_impl`` (on the whole window), so by default ``mean`` as it is."""
        return mean

    def _commit_window(self, window) -> None:
        """Hook: keep a filter's own state after a step (``StepUpdate.window``); the UKF has none."""

    # ---- batch ---------------------------------------------------------------------------------------

    def filter(self, ys, us=None, Qs=None) -> FilterResult:
        """Filter a whole sequence: ``ys`` (T, p), ``us`` a sequence of T inputs (or None), ``Qs`` (T, n, n).

        Continues from the current state (call ``reset()`` first for a fresh run). Returns the filtered
        means (T, n) and covariances (T, n, n).
        """
        ys = np.asarray(ys, dtype=float)
        if ys.ndim == 1 and self.p == 1:
            ys = ys[:, None]
        if ys.ndim != 2 or ys.shape[1] != self.p:
            raise ValueError(f'ys must have shape (T, {self.p}), got {ys.shape}')
        T = ys.shape[0]
        if us is not None and len(us) != T:
            raise ValueError(f'us must have length T = {T}, got {len(us)}')
        if Qs is not None:
            Qs = np.asarray(Qs, dtype=float)
            if Qs.shape != (T, self.n, self.n):
                raise ValueError(f'Qs must have shape ({T}, {self.n}, {self.n}), got {Qs.shape}')
        means = np.empty((T, self.n))
        covs = np.empty((T, self.n, self.n))
        for k in range(T):
            estimate = self.step(ys[k], None if us is None else us[k], None if Qs is None else Qs[k])
            means[k] = estimate.mean
            covs[k] = estimate.cov
        return FilterResult(means, covs)


def feasible(x: np.ndarray, bounds: Bounds) -> bool:
    """Whether ``x`` (d,) lies within ``bounds`` (dimension d); a cheap test for every step."""
    return bool((x >= bounds.lower).all() and (x <= bounds.upper).all())


def _picked_states(H: np.ndarray):
    """Indices (p,) of the states a selection matrix H (p, n) picks (every row a row of the identity), else
    None. Selecting is exact (H x computes 1 * x_i + 0 * ...), so the filters may index instead of multiply."""
    picked = np.argmax(H, axis=1)
    if np.array_equal(H, np.eye(H.shape[1])[picked]):
        return picked
    return None
