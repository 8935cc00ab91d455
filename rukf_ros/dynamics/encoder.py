"""Incremental encoder: the angle quantised to whole counts."""
import math

import numpy as np

from rukf_ros.settings import Setting

from .motor_constants import MOTOR

__all__ = ['COUNTS_PER_REV', 'Encoder']

#: :class:`Encoder`'s ``counts_per_rev`` (motor_sim's parameter of the name): declared here, checked there.
COUNTS_PER_REV = Setting('counts_per_rev', MOTOR.counts_per_rev, 'encoder counts per revolution', minimum=1,
                         maximum=1 << 30)


class Encoder:
    """Quantises an angle to ``counts_per_rev`` counts per revolution.

    The reading is the nearest count (round half to even) times the resolution, so the quantisation
    error is uniform on ``[-resolution/2, resolution/2]`` with variance ``resolution^2 / 12``
    (``noise_variance``) and no bias -- the measurement noise an estimator should assume.
    """

    def __init__(self, counts_per_rev=COUNTS_PER_REV.default):
        COUNTS_PER_REV.validate(counts_per_rev)
        self.counts_per_rev = int(counts_per_rev)
        self.resolution = 2.0 * math.pi / self.counts_per_rev
        self.noise_variance = self.resolution ** 2 / 12.0

    def counts(self, theta):
        """Integer count(s) for angle(s) theta (rad); scalar -> int, array -> int64 array."""
        if isinstance(theta, float):
            # The 1 kHz loop's case, in plain floats: round() is round-half-to-even like np.rint.
            if not math.isfinite(theta):
                raise ValueError(f'theta must be finite, got {theta!r}')
            return round(theta / self.resolution)
        theta_arr = np.asarray(theta, dtype=float)
        if not np.all(np.isfinite(theta_arr)):
            raise ValueError(f'theta must be finite, got {theta!r}')
        counts = np.rint(theta_arr / self.resolution).astype(np.int64)
        return int(counts) if counts.ndim == 0 else counts

    def measure(self, theta):
        """Quantised angle (rad): scalar -> float, array -> array of the same shape."""
        return self.counts(theta) * self.resolution

    def __repr__(self):
        return f'Encoder(counts_per_rev={self.counts_per_rev})'
