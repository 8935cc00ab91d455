"""The friction parameters' process noise matched to the innovations (covariance matching on the NIS).

Why (docs/algorithms.md, "Friction-parameter bandwidth from the innovations"): how fast the estimates of alpha may
move is the alpha block of Q. With the right friction basis the default is right: the innovations are consistent
(their mean NIS is about 1) and the estimates are steady. With a wrong basis (omega_s 0.01 against a true 2.4) no
constant alpha fits the friction: the estimates must follow the velocity, the default noise makes them too slow,
and the innovations say so -- the mean NIS rises to 1.4-1.7. The paper's RUKF gets the bandwidth it needs there from
its restarts, with alpha jitter a thousand times the UKF's in either basis. Here the alpha block of Q is scaled by
``lambda >= 1`` so that a running mean of the NIS stays at 1: the default noise while the innovations are
consistent, more only while they say the parameters lag.

The law, per step of ``dt`` (s), with time constant ``tau`` (s)::

    m          <- m + dt / (tau / 5) * (min(NIS, cap) - m)        running mean of the NIS (1 at the start)
    log lambda <- clip(log lambda + dt / tau * log m, 0, log max_scale)

``lambda`` integrates the log of the NIS mean, so it rises while ``m > 1`` and falls back to 1 while ``m < 1``; the
cap keeps one outlier (an encoder glitch) from moving it. The scale applied is ``lambda`` rounded to steps of 1 %
in its log, so that a steady ``lambda`` keeps one (read-only) Q, which the filter checks once.
"""
import math

import numpy as np

#: The running NIS mean follows five times faster than the scale it drives.
MEAN_SPEEDUP = 5.0
#: One step's NIS counts at most this much (a 5-sigma innovation): a glitch moves the mean by a bounded amount.
NIS_CAP = 25.0
#: The applied scale moves in steps of 1 % (in its log), so that a steady scale keeps one Q.
LOG_STEP = 0.01


class InnovationMatchedScale:
    """The scale ``lambda`` of a block of the process noise, driven by the innovations (module docstring).

    ``time_constant`` (s) > 0 sets how fast it moves; ``max_scale`` >= 1 bounds it. Per filter step:
    :meth:`update` with the NIS of the last measurement and the interval, then :meth:`apply` to the step's Q.
    """

    def __init__(self, indices, time_constant: float, max_scale: float):
        if not time_constant > 0.0 or not math.isfinite(time_constant):
            raise ValueError(f'time_constant must be a finite number > 0, got {time_constant!r}')
        if not max_scale >= 1.0 or not math.isfinite(max_scale):
            raise ValueError(f'max_scale must be a finite number >= 1, got {max_scale!r}')
        self.indices = np.asarray(indices, dtype=int)
        self.time_constant = float(time_constant)
        self.max_log_scale = math.log(max_scale)
        self.reset()

    def reset(self) -> None:
        """Back to the default noise (scale 1) and a consistent NIS history (mean 1)."""
        self.nis_mean = 1.0
        self.log_scale = 0.0
        self._level = 0
        self._cache: tuple[np.ndarray, int, np.ndarray] | None = None     # (base Q, level, scaled Q)

    @property
    def scale(self) -> float:
        """The factor applied to the block's process noise now (``exp`` of the rounded log scale)."""
        return math.exp(self._level * LOG_STEP)

    def update(self, nis: float, dt: float) -> float:
        """Take one step's NIS (ignored when not finite: a first or rejected step) over ``dt`` s; the new scale."""
        if math.isfinite(nis) and dt > 0.0:
            tau = self.time_constant
            self.nis_mean += min(dt * MEAN_SPEEDUP / tau, 1.0) * (min(nis, NIS_CAP) - self.nis_mean)
            step = dt / tau * math.log(max(self.nis_mean, 1e-6))
            self.log_scale = min(max(self.log_scale + step, 0.0), self.max_log_scale)
            self._level = int(round(self.log_scale / LOG_STEP))
        return self.scale

    def apply(self, Q: np.ndarray) -> np.ndarray:
        """``Q`` (n, n) with the block's rows and columns scaled by the current scale: ``Q`` itself at scale 1,
        else a read-only copy, the same object while neither ``Q`` nor the rounded scale changes."""
        if self._level == 0:
            return Q
        cache = self._cache
        if cache is not None and cache[0] is Q and cache[1] == self._level:
            return cache[2]
        scaled = np.array(Q, dtype=float)
        idx = self.indices
        root = math.sqrt(self.scale)        # rows and columns by sqrt: a correlated block keeps its correlation
        scaled[idx, :] *= root
        scaled[:, idx] *= root
        scaled.flags.writeable = False
        self._cache = (Q, self._level, scaled)
        return scaled


def alpha_noise_adaptation(time_constant: float, max_scale: float, indices=(2, 3, 4)
                           ) -> InnovationMatchedScale | None:
    """The adaptation of the alpha block (state indices 2..4) for the estimator's settings; None when off
    (``time_constant`` 0)."""
    if time_constant == 0.0:
        return None
    return InnovationMatchedScale(indices, time_constant, max_scale)
