"""Result containers of the filters: a Gaussian estimate, a smoothed window, a filtered sequence.

Shapes: ``n`` state dimension, ``L`` window length, ``T`` number of samples.
"""
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


@dataclass(frozen=True)
class GaussianEstimate:
    """A Gaussian state estimate: ``mean`` (n,) and ``cov`` (n, n).

    The arrays are read-only views of the filter's state (no copy on every step); copy them if you
    need to modify them.
    """

    mean: np.ndarray
    cov: np.ndarray

    @property
    def std(self) -> np.ndarray:
        """Marginal standard deviations, sqrt(diag(cov)), shape (n,)."""
        return np.sqrt(np.maximum(np.diagonal(self.cov), 0.0))


class WindowEstimate(NamedTuple):
    """The receding-horizon window after a step, oldest sample first.

    ``means`` (L, n): the fixed-lag smoothed means of x[k-L+1] .. x[k] given y[1..k];
    ``cov`` (nL, nL): their joint covariance, block (i, j) = cov(x[k-L+1+i], x[k-L+1+j]).
    """

    means: np.ndarray
    cov: np.ndarray


class FilterResult(NamedTuple):
    """Filtered estimates of a whole sequence: ``means`` (T, n), ``covs`` (T, n, n)."""

    means: np.ndarray
    covs: np.ndarray
