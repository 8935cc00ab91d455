"""The paper's tracking reference (Section 4, Fig. 3).

    theta_r(t) = A sin(2 pi f_e t) sin(2 pi f_c t)

with A = 2.8 rad, envelope f_e = 0.01 Hz (``sin(0.02 pi t)``) and carrier f_c = 1 Hz (``sin(2 pi t)``).
The envelope vanishes at t = 0, 50, 100, ... s: those are the low-velocity stretches of the experiment.
Derivatives are exact (product rule), not finite differences, so the feed-forward torque
``J * alpha_r`` carries no differentiation noise.
"""
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from rukf_ros.settings import setting, validate_fields


class ReferenceSample(NamedTuple):
    """Angle (rad), velocity (rad/s) and acceleration (rad/s^2); scalars or arrays shaped like ``t``."""

    theta: np.ndarray
    omega: np.ndarray
    alpha: np.ndarray


@dataclass(frozen=True)
class PaperReference:
    """``theta_r(t) = amplitude * sin(2 pi envelope_hz t) * sin(2 pi carrier_hz t)`` (the controller node's
    parameters of the same names)."""

    amplitude: float = setting(2.8, 'reference amplitude', unit='rad', minimum=-1e3, maximum=1e3)
    envelope_hz: float = setting(0.01, 'reference envelope frequency', unit='Hz', minimum=0.0, maximum=1e3)
    carrier_hz: float = setting(1.0, 'reference carrier frequency', unit='Hz', minimum=0.0, maximum=1e3)

    def __post_init__(self):
        validate_fields(self)

    def evaluate(self, t) -> ReferenceSample:
        """``(theta_r, omega_r, alpha_r)`` at times ``t`` (s; scalar or any array shape)."""
        t = np.asarray(t, dtype=float)
        a = 2.0 * np.pi * self.envelope_hz
        b = 2.0 * np.pi * self.carrier_hz
        sa, ca = np.sin(a * t), np.cos(a * t)
        sb, cb = np.sin(b * t), np.cos(b * t)
        theta = self.amplitude * sa * sb
        omega = self.amplitude * (a * ca * sb + b * sa * cb)
        alpha = self.amplitude * (-(a * a + b * b) * sa * sb + 2.0 * a * b * ca * cb)
        return ReferenceSample(theta, omega, alpha)

    def envelope(self, t) -> np.ndarray:
        """``|sin(2 pi envelope_hz t)|`` in [0, 1]: small where the motion is slow."""
        return np.abs(np.sin(2.0 * np.pi * self.envelope_hz * np.asarray(t, dtype=float)))

    @property
    def envelope_half_period(self) -> float:
        """Spacing of the envelope minima (s): 50 s for the paper's reference."""
        return 0.5 / self.envelope_hz if self.envelope_hz > 0 else np.inf
