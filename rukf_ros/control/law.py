"""Controller law of the paper's Fig. 2: PD on the estimated state plus adaptive friction compensation.

    u = J alpha_r + kp (theta_r - theta_hat) + kd (omega_r - omega_hat) + F_f(omega_c; alpha_hat, omega_s)
    u_applied = clip(u, -torque_limit, +torque_limit)

``F_f`` is the Stribeck model of eq. (29) with the *estimator's* Stribeck velocity (2.4 unbiased, 0.01
biased) and the estimated parameters; ``omega_c`` is the estimated velocity (the paper's choice) or the
reference velocity (smooth, no sign chattering from a noisy estimate near zero). The offline experiment
and the ROS controller node both call :class:`FrictionCompensatingPD`, so the law lives only here.
"""
import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from rukf_ros.dynamics.motor import MIN_INERTIA
from rukf_ros.dynamics.motor_constants import MOTOR
from rukf_ros.settings import Setting, setting, validate_fields

COMPENSATION_VELOCITIES = ('estimate', 'reference')


def stribeck_torque(omega: float, alpha0: float, alpha1: float, alpha2: float, omega_s: float) -> float:
    """Eq. (29) for one scalar velocity (N m): the per-sample fast path of
    ``rukf_ros.dynamics.friction.friction_torque`` (a numpy call costs more than the formula here, and
    this runs twice per 1 kHz sample); the tests check that the two agree."""
    if omega == 0.0:
        return 0.0
    r = omega / omega_s
    magnitude = alpha0 + alpha1 * math.exp(-r * r)
    return (magnitude if omega > 0.0 else -magnitude) + alpha2 * omega


def delay_margin(kp: float, kd: float, J: float) -> float:
    """The extra loop delay (s) at which the PD loop on a rigid inertia starts to oscillate: the phase margin
    over the crossover frequency of the loop gain ``L(s) = (kd s + kp) / (J s^2)``.

    At crossover ``|L(j w)| = 1``: ``J^2 w^4 = kd^2 w^2 + kp^2``, so ``w_c^2 = (kd^2 + sqrt(kd^4 + 4 J^2 kp^2)) /
    (2 J^2)``; the phase of ``L`` there is ``-pi + atan(kd w_c / kp)``, and a delay ``tau`` takes ``w_c tau`` from
    it. Continuous time: a sampled loop spends about one sample of it already (the command of sample k acts
    from k + 1). ``inf`` without feedback, 0 without damping. Friction only adds damping; saturation makes
    an unstable loop a limit cycle at the torque limit instead of an unbounded one.
    """
    kp, kd, J = float(kp), float(kd), float(J)
    if not (math.isfinite(J) and J > 0):
        raise ValueError(f'J must be finite and > 0, got {J!r}')
    if not (math.isfinite(kp) and math.isfinite(kd) and kp >= 0 and kd >= 0):
        raise ValueError(f'kp and kd must be finite and >= 0, got {kp!r}, {kd!r}')
    if kp == 0.0 and kd == 0.0:
        return math.inf
    # w_c = sqrt((kd^2 + hypot(kd^2, 2 J kp)) / 2) / J: the same, written so that no square of J or of a gain
    # under- or overflows (J 1e-200 made J^2 zero).
    crossover = math.sqrt((kd * kd + math.hypot(kd * kd, 2.0 * J * kp)) / 2.0) / J
    if crossover == 0.0:           # gains so small that the loop crosses over below the smallest double
        return math.inf
    if math.isinf(crossover):      # so fast that no delay is left to spare
        return 0.0
    return math.atan2(kd * crossover, kp) / crossover


#: The largest PD gain and torque limit accepted (kp in N m/rad, kd in N m s/rad, the limit in N m).
GAIN_LIMIT = 1e6

#: The compensation model of :class:`FrictionCompensatingPD` (its ``J`` and ``omega_s``; the controller node's
#: parameters of the same names). Constructor arguments, not a dataclass: declared here, checked there.
MODEL_INERTIA = Setting('J', MOTOR.J, 'model moment of inertia for the feed-forward', unit='kg m^2',
                        minimum=MIN_INERTIA, maximum=1e3)
MODEL_OMEGA_S = Setting('omega_s', MOTOR.omega_s, "Stribeck velocity of the compensation model, normally the "
                        "estimator's", unit='rad/s', positive=True, maximum=1e3)


@dataclass(frozen=True)
class ControllerGains:
    """PD gains, saturation and compensation switches (the controller node's parameters of the same names).

    Defaults: closed-loop natural frequency ``wn = 120 rad/s`` with damping ``zeta = 0.7`` on
    ``J = 0.01 kg m^2`` (``kp = J wn^2``, ``kd = 2 zeta J wn``), and a 5 N m limit (about 2.5x the peak
    torque the paper's reference needs). With these the tracking error stays below one encoder count
    once the friction estimate has converged; see docs/paper_report/report.md for the gain survey.
    """

    kp: float = setting(144.0, 'proportional gain', unit='N m/rad', minimum=0.0, maximum=GAIN_LIMIT, runtime=True)
    kd: float = setting(1.68, 'derivative gain', unit='N m s/rad', minimum=0.0, maximum=GAIN_LIMIT, runtime=True)
    torque_limit: float = setting(5.0, 'symmetric torque saturation', unit='N m', positive=True, maximum=GAIN_LIMIT,
                                  runtime=True)
    compensation: bool = setting(True, 'add the estimated friction torque', runtime=True)
    compensation_velocity: str = setting('estimate', 'velocity at which friction is compensated',
                                         choices=COMPENSATION_VELOCITIES, runtime=True)
    feedforward: bool = setting(True, 'add J * alpha_r', runtime=True)

    def __post_init__(self):
        validate_fields(self)

    @classmethod
    def field_names(cls):
        """The names of the gain fields, in declaration order."""
        return tuple(f.name for f in fields(cls))


class ControlOutput(NamedTuple):
    """One control step (N m). ``torque`` is what is applied (after saturation);
    ``feedback`` the PD part, ``compensation`` the friction estimate added, ``feedforward`` ``J alpha_r``,
    ``saturated`` whether the limit was hit."""

    torque: float
    feedback: float
    compensation: float
    feedforward: float
    saturated: bool


class FrictionCompensatingPD:
    """``u = J alpha_r + PD(reference - estimate) + F_f(omega_c; alpha_hat)``, saturated.

    Args:
        gains: :class:`ControllerGains`.
        J: moment of inertia used for the feed-forward (kg m^2; :data:`MODEL_INERTIA`).
        omega_s: Stribeck velocity of the compensation model (rad/s), normally the estimator's
            (:data:`MODEL_OMEGA_S`).
    """

    def __init__(self, gains: ControllerGains, J: float, omega_s: float):
        if not isinstance(gains, ControllerGains):
            raise ValueError(f'gains must be a ControllerGains, got {type(gains).__name__}')
        MODEL_INERTIA.validate(J)
        MODEL_OMEGA_S.validate(omega_s)
        self.gains = gains
        self.J = float(J)
        self.omega_s = float(omega_s)

    def torque(self, theta_r, omega_r, alpha_r, theta_hat, omega_hat, alpha_hat, omega_s=None) -> ControlOutput:
        """Control torque for one sample.

        Args:
            theta_r, omega_r, alpha_r: reference angle (rad), velocity (rad/s), acceleration (rad/s^2).
            theta_hat, omega_hat: estimated angle and velocity.
            alpha_hat: estimated friction parameters ``[alpha0, alpha1, alpha2]``, shape (3,).
            omega_s: Stribeck velocity of the compensation for this sample (an estimated one); default the
                constructor's.
        Raises:
            ValueError: if any input is not finite or ``alpha_hat`` is not of shape (3,).
        """
        alpha_hat = np.asarray(alpha_hat, dtype=float)
        if alpha_hat.shape != (3,):
            raise ValueError(f'alpha_hat must have shape (3,), got {alpha_hat.shape}')
        values = (theta_r, omega_r, alpha_r, theta_hat, omega_hat, *alpha_hat.tolist())
        if not all(math.isfinite(v) for v in values):
            raise ValueError('controller inputs must be finite (reference, estimate and alpha_hat)')
        g = self.gains
        feedback = g.kp * (theta_r - theta_hat) + g.kd * (omega_r - omega_hat)
        feedforward = self.J * alpha_r if g.feedforward else 0.0
        if g.compensation:
            omega_c = omega_hat if g.compensation_velocity == 'estimate' else omega_r
            compensation = stribeck_torque(float(omega_c), float(alpha_hat[0]), float(alpha_hat[1]),
                                           float(alpha_hat[2]), self.omega_s if omega_s is None else omega_s)
        else:
            compensation = 0.0
        demanded = feedforward + feedback + compensation
        applied = min(max(demanded, -g.torque_limit), g.torque_limit)
        return ControlOutput(float(applied), float(feedback), compensation, float(feedforward),
                             applied != demanded)
