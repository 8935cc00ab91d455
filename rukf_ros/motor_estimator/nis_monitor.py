"""Filter consistency from its NIS: a consistent filter's NIS (one measurement) is chi-square(1) distributed,
mean 1. :class:`NisMonitor` keeps the mean of the last :data:`NIS_WINDOW` values and reports when it has
stayed outside its chi-square band (:func:`nis_band`) for :data:`NIS_WINDOW` samples in a row (the
reference run's longest excursion is 93 samples). :func:`innovation_log_likelihood`: the log density a
scalar innovation and its NIS give (the noise fit's objective, the bound-escape trial's score).
"""
import math
from collections import deque

import numpy as np

#: Samples in the NIS mean (and the patience before it is reported).
NIS_WINDOW = 1000


def innovation_log_likelihood(innovation, nis):
    """The Gaussian log density of scalar innovations ``e`` from their NIS ``e^2 / S``: ``-(log(2 pi S) + NIS) / 2``
    with ``S = e^2 / NIS`` (floats or arrays of one shape; defined where ``NIS > 0`` and ``e != 0``)."""
    S = np.square(innovation) / nis
    return -0.5 * (np.log(2.0 * math.pi * S) + nis)


def nis_band(samples: int = NIS_WINDOW, tail: float = 5e-4) -> tuple[float, float]:
    """Two-sided band of the mean of ``samples`` independent chi-square(1) values (a consistent filter's
    NIS), each side holding probability ``tail``: ``chi2.ppf(q, N) / N`` by the Wilson-Hilferty cube
    approximation (within 0.2 % of the exact quantile for N >= 100)."""
    z = _normal_quantile(1.0 - tail)
    k = float(samples)
    width = math.sqrt(2.0 / (9.0 * k))
    centre, half = 1.0 - 2.0 / (9.0 * k), z * width
    return (centre - half) ** 3, (centre + half) ** 3


def _normal_quantile(p: float) -> float:
    """Standard normal quantile by bisection on erfc (p in (0.5, 1))."""
    lo, hi = 0.0, 40.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if 0.5 * math.erfc(mid / math.sqrt(2.0)) > 1.0 - p:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


class NisMonitor:
    """Rolling mean of the NIS values it is given (``add``), and whether it left its band for long."""

    def __init__(self, window: int = NIS_WINDOW):
        self.window = window
        self.band = nis_band(window)
        self.clear()

    def clear(self) -> None:
        """Forget all values and the out-of-band count."""
        self._values: deque = deque()
        self._sum = 0.0
        self._added = 0
        self.out_of_band = 0      # samples in a row with the (full) window's mean outside the band

    def add(self, nis: float) -> None:
        """Add one NIS value; counts the samples in a row with the full window's mean outside the band."""
        values = self._values
        values.append(nis)
        self._sum += nis
        self._added += 1
        if len(values) > self.window:
            self._sum -= values.popleft()
            if self._added % self.window == 0:
                self._sum = math.fsum(values)   # no drift of the running sum
            lo, hi = self.band
            self.out_of_band = self.out_of_band + 1 if not lo <= self._sum / self.window <= hi else 0

    @property
    def samples(self) -> int:
        """How many values the mean holds now (at most ``window``)."""
        return len(self._values)

    @property
    def mean(self) -> float | None:
        """Mean of the last (up to ``window``) values, or None before the first."""
        return self._sum / len(self._values) if self._values else None

    def problem(self) -> str:
        """A one-line description when the mean has been out of its band for ``window`` samples, else ''."""
        if self.out_of_band < self.window:
            return ''
        lo, hi = self.band
        return (f'NIS mean {self.mean:.3g} outside its chi-square band [{lo:.3g}, {hi:.3g}] '
                f'for {self.out_of_band} samples')
