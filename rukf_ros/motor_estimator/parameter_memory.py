"""A limited memory for random-walk parameters of the state (log omega_s, the alphas): a variance never falls
below what the last ``memory`` seconds of data, with the prior, support, and the mean returns toward the prior's
as the information the data gave it is forgotten (stabilised forgetting).

Why (docs/algorithms.md, "The Stribeck velocity's memory"): the friction law depends on omega_s only where the
velocity is near it. An estimate pushed far below the velocities the motor runs at (or far above them), or onto
a bound, sits on a plateau of the likelihood: the data there carry no information on omega_s, so the posterior
variance stays as small as the informative data before made it, the sigma points probe only that plateau, and no
gain ever points back. The UKF's clipped sigma points make it worse at a bound: every step halves the clipped
component's variance again.

The rule: the information the filter gained on the component at step k is ``1/P_k - 1/(P_{k-1} + Q_k)`` (its
precision after the update less that after the prediction; the sum over steps telescopes to the precision gained
less the precision the random walk took away, whatever the filter). The UKF predicts from its sigma points
clipped onto the bounds: near a bound the prediction is that clipped set's variance (:func:`clipped_variances`),
the clipping's shrinkage is not counted as information, and the floor is clipped by the same ratio (once: it never
compounds). With ``I`` the information of the steps of the last ``memory`` seconds, the variance is kept at or
above ``1 / (1/prior + I)`` -- the posterior variance the prior and those data alone would give -- by raising
that component's process noise of the next step when it would fall below, once a whole memory has passed since
the reset. While the data inform the parameter the floor is below the filter's own variance and nothing changes;
on a plateau ``I`` falls to 0 within ``memory`` seconds and the variance returns to the prior's, so the sigma
points reach where the data speak again. (The alphas get the same floor: an omega_s near 0 hides alpha1 from the
data, and a friction estimate above every torque applied predicts the motor stuck, which hides all three.)

The mean: a variance back at the prior's does not move a mean that no data reach (a glitch left alpha1 at -3 N m,
where omega_s at its bound hides it). What is forgotten is the data's information, so the data's pull on the
mean goes with it: in information form the data's part (precision and precision-weighted mean beyond the prior's)
shrinks by one factor, the data's own mean is kept, and ``mean - prior mean`` shrinks by the factor
``rho = (Lf - L0) L / (Lf (L - L0))`` of :meth:`ParameterMemory._forget_mean` (``L`` the precision before the
raise, ``Lf`` after, ``L0`` the prior's): with no information left the mean is the prior's. The factors of
successive steps telescope; :meth:`ParameterMemory.shift` gives the moved mean once a move exceeds a tenth of a
std, and the estimator restarts its filter from it.
"""
import collections

import numpy as np


class ParameterMemory:
    """The variance floors of the state components ``indices`` (see the module docstring), each on its own.

    ``memory`` (s) > 0; per component its prior variance (> 0). Per filter step: :meth:`process_noise` before
    (the Q to pass), :meth:`record` after (the filtered covariance).
    """

    def __init__(self, indices, memory: float, prior_variances, prior_means=None):
        self.indices = np.asarray(indices, dtype=int)
        self.memory = float(memory)
        self.prior_precision = 1.0 / np.asarray(prior_variances, dtype=float)
        # Where the forgotten information goes: back to the prior's mean (None: the variance floor only).
        self.prior_means = None if prior_means is None else np.asarray(prior_means, dtype=float)
        self.raised_steps = 0          # steps whose process noise was raised (diagnostics, tests)
        self.shifts = 0                # means moved back toward the prior (diagnostics, tests)
        self.reset(1.0 / self.prior_precision)

    def reset(self, variances) -> None:
        """Forget all information; the filter now has these variances of the components."""
        self._steps: collections.deque[tuple[float, np.ndarray]] = collections.deque()  # (stamp, information)
        self._information = np.zeros(self.indices.size)
        self._variance = np.array(variances, dtype=float)
        self._predicted = self._variance.copy()
        self._first_stamp: float | None = None
        self._full = False           # a whole memory of steps seen since the reset
        self._retained = np.ones(self.indices.size)     # the data's share of (mean - prior mean) not yet applied

    @property
    def floor(self) -> np.ndarray:
        """The variances the components are kept at or above for the next step, once a whole memory has passed
        since the reset (before, the data since the reset are all the filter has: it holds its own variance)."""
        return 1.0 / (np.maximum(self._information, 0.0) + self.prior_precision)

    def process_noise(self, Q: np.ndarray, start_variances: np.ndarray | None = None) -> np.ndarray:
        """The process noise for the next step: ``Q`` itself, or a copy with the components' variances raised so
        that their predicted variances reach :attr:`floor`. ``start_variances``: the variances the filter predicts
        from, when not the last filtered ones (the UKF's clipped sigma points): the floor is then scaled by the
        same ratio, so that the clipping acts on it once, as on the filter's variance, and never compounds."""
        idx = self.indices
        floor = self.floor
        if start_variances is None:
            start = self._variance
        else:   # the floor is clipped as the filter's own variance is: once, by the same ratio
            start = start_variances
            floor = floor * np.minimum(start / self._variance, 1.0)
        predicted = start + Q[idx, idx]
        low = floor > predicted
        if self._full and low.any():
            self._forget_mean(low, self._variance + Q[idx, idx], self.floor)
            Q = Q.copy()
            Q[idx[low], idx[low]] = floor[low] - start[low]
            predicted = np.where(low, floor, predicted)
            self.raised_steps += 1
        self._predicted = predicted
        return Q

    def _forget_mean(self, low, variance, floor) -> None:
        """Stabilised forgetting of the mean: the precision of a raised component falls from ``1/variance`` to
        ``1/floor``, and the information forgotten is the data's, not the prior's. In information form the data
        part ``(D, D m_d)`` (the precision and precision-weighted mean beyond the prior's) is scaled by one factor,
        so the data's own mean ``m_d`` is kept and the mean becomes ``(L0 mu0 + D' m_d) / (L0 + D')``:
        ``mean - mu0`` shrinks by ``rho = (Lf - L0) L / (Lf (L - L0))`` (L = 1/variance, Lf = 1/floor). The
        factors of successive steps multiply (they telescope), so they are collected in ``_retained`` and
        applied by :meth:`shift` when they matter."""
        if self.prior_means is None:
            return
        L0 = self.prior_precision
        L = 1.0 / variance
        Lf = 1.0 / floor
        informed = low & (Lf < L) & (L > L0)
        with np.errstate(divide='ignore', invalid='ignore'):
            rho = np.where(informed, (Lf - L0) * L / (Lf * (L - L0)), 1.0)
        self._retained *= np.clip(rho, 0.0, 1.0)

    def shift(self, mean: np.ndarray, cov: np.ndarray, threshold: float = 0.1) -> np.ndarray | None:
        """The components' mean moves collected so far: ``mean`` (n,) with each of them moved to
        ``mu0 + retained (mean - mu0)``, or None while no move is more than ``threshold`` of its std (they are
        kept for later: applying one is a restart of the filter, which a window filter pays with its window)."""
        if self.prior_means is None or np.all(self._retained == 1.0):
            return None
        idx = self.indices
        move = (self._retained - 1.0) * (mean[idx] - self.prior_means)
        std = np.sqrt(np.maximum(cov[idx, idx], 0.0))
        if not np.any(np.abs(move) > threshold * std):
            return None
        moved = np.array(mean, dtype=float)
        moved[idx] += move
        self._retained[:] = 1.0
        self.shifts += 1
        return moved

    def record(self, stamp: float, cov: np.ndarray) -> None:
        """After the step answering ``stamp`` (the filtered ``cov`` (n, n)): count its information and forget
        what is older than ``memory``."""
        idx = self.indices
        variance = np.maximum(cov[idx, idx], 1e-300)
        information = 1.0 / variance - 1.0 / self._predicted
        if np.isfinite(information).all():
            self._steps.append((stamp, information))
            self._information += information
        if self._first_stamp is None:
            self._first_stamp = stamp
        self._full = self._full or stamp - self._first_stamp >= self.memory
        steps = self._steps
        while steps and stamp - steps[0][0] >= self.memory:
            self._information -= steps.popleft()[1]
        if not steps:
            self._information[:] = 0.0           # (no running-sum rounding left behind)
        self._variance = variance


def clipped_variances(mean: np.ndarray, cov: np.ndarray, points, lower: np.ndarray, upper: np.ndarray,
                      indices) -> np.ndarray | None:
    """The variances of components ``indices`` of the UKF's sigma points of ``N(mean, cov)`` clipped onto
    ``[lower, upper]`` (random-walk components: F leaves them as they are), or None when no sigma point of them
    is clipped (the variances are then the filter's own) or ``cov`` has no Cholesky factor."""
    idx = np.asarray(indices, dtype=int)
    reach = points.scale * np.sqrt(np.maximum(np.diag(cov)[idx], 0.0))
    if np.all(mean[idx] - reach > lower[idx]) and np.all(mean[idx] + reach < upper[idx]):
        return None
    try:
        factor = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return None
    rows = mean[idx, None] + points.spread(factor)[idx]
    rows = np.minimum(np.maximum(rows, lower[idx, None]), upper[idx, None])
    deviation = rows - (rows @ points.wm)[:, None]
    return (deviation * deviation) @ points.wc
