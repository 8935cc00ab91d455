"""A limited memory for random-walk parameters of the state (log omega_s, alpha1): a variance never falls below
what the last ``memory`` seconds of data, with the prior, support.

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
points reach where the data speak again. (alpha1 gets the same floor: an omega_s near 0 hides it from the data.)
"""
import collections

import numpy as np


class ParameterMemory:
    """The variance floors of the state components ``indices`` (see the module docstring), each on its own.

    ``memory`` (s) > 0; per component its prior variance (> 0). Per filter step: :meth:`process_noise` before
    (the Q to pass), :meth:`record` after (the filtered covariance).
    """

    def __init__(self, indices, memory: float, prior_variances):
        self.indices = np.asarray(indices, dtype=int)
        self.memory = float(memory)
        self.prior_precision = 1.0 / np.asarray(prior_variances, dtype=float)
        self.raised_steps = 0          # steps whose process noise was raised (diagnostics, tests)
        self.reset(1.0 / self.prior_precision)

    def reset(self, variances) -> None:
        """Forget all information; the filter now has these variances of the components."""
        self._steps: collections.deque[tuple[float, np.ndarray]] = collections.deque()  # (stamp, information)
        self._information = np.zeros(self.indices.size)
        self._variance = np.array(variances, dtype=float)
        self._predicted = self._variance.copy()
        self._first_stamp: float | None = None
        self._full = False           # a whole memory of steps seen since the reset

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
            Q = Q.copy()
            Q[idx[low], idx[low]] = floor[low] - start[low]
            predicted = np.where(low, floor, predicted)
            self.raised_steps += 1
        self._predicted = predicted
        return Q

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
