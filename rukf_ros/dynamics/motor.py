"""DC motor with Stribeck friction, ``J dw/dt = u - F_f(w)``, ``dtheta/dt = w``, as a Filippov system.

With state ``x = [theta, omega]`` the one discontinuity surface is ``sigma = omega`` (gradient
``[0, 1]``); the base field is the ``omega < 0`` side (sign(omega) = -1) and the jump across the surface
is ``Delta = [0, -2 s(omega) / J]`` with ``s(omega) = alpha0 + alpha1 exp(-(omega/omega_s)^2)``.
Eq. (11) gives ``mu = (u + s - alpha2 omega) / (2 s)``, which at omega = 0 is inside [0, 1] exactly when
``|u| <= alpha0 + alpha1`` -- the stick condition -- and the band of eq. (6) is
``eps = dt (|u| + |alpha0 + alpha1|) / J``.

``MotorPlant.advance`` integrates this with explicit Euler on internal substeps (zero-order hold on the
torque) through a scalar fast path in plain floats; ``motor_filippov_system`` builds the same model on
the general ``FilippovSystem`` and the tests prove the two equal to rounding.

Explicit Euler on the band is only as good as the band is thin: on a light rotor (J 2e-6 under 1 N m) the band
of a 0.1 ms substep is 75 rad/s wide and swallows the whole slip (the motor "sticks" at 0 instead of running
at 35 rad/s), and at J 5e-7 Euler on the viscous term diverges. ``advance`` therefore shortens the substep
where needed (:func:`motor_max_substep`): the band of one substep stays below :data:`BAND_FRACTION` of the
Stribeck velocity and below :data:`BAND_LIMIT`, and ``h alpha2 / J`` below 1/2. For the defaults (J 0.01)
that is longer than the 0.1 ms substep even at 50 N m, so nothing changes there.
"""
import math
from dataclasses import dataclass

import numpy as np

from rukf_ros.settings import Setting, setting, validate_fields

from .filippov import DiscontinuitySurface, FilippovSystem
from .friction import StribeckFriction
from .motor_constants import MOTOR

__all__ = ['MIN_INERTIA', 'PLANT_SUBSTEP', 'MotorParameters', 'MotorPlant', 'motor_filippov_system', 'motor_eps_max',
           'motor_max_substep']

#: The Filippov band of one substep is kept below this fraction of the Stribeck velocity ...
BAND_FRACTION = 0.25
#: ... and below this velocity (rad/s; a large Stribeck velocity must not allow a wide band).
BAND_LIMIT = 1.0
#: The smallest moment of inertia accepted (kg m^2): below a micro motor's rotor (about 1e-9), and far above where
#: J^2 underflows (J 1e-200 ended the controller in a ZeroDivisionError).
MIN_INERTIA = 1e-10
#: :class:`MotorPlant`'s ``substep`` (motor_sim's parameter of the name): a constructor argument, declared here,
#: checked there.
PLANT_SUBSTEP = Setting('substep', 1e-4, 'plant integration step; shortened where a light rotor under a large '
                        'torque needs it (at most 2000 substeps per sample: a J too light for max_torque is refused)',
                        unit='s', minimum=1e-7, maximum=1.0)


@dataclass(frozen=True)
class MotorParameters:
    """Inertia J (kg m^2), friction alpha = (alpha0, alpha1, alpha2), Stribeck velocity omega_s (rad/s): the
    simulated motor's truth (motor_sim's parameters of the same names are these declarations)."""

    J: float = setting(MOTOR.J, 'true moment of inertia', unit='kg m^2', minimum=MIN_INERTIA, maximum=1e3)
    alpha: tuple[float, float, float] = setting(
        MOTOR.alpha, 'true friction parameters [alpha0 (N m), alpha1 (N m), alpha2 (N m s/rad)]',
        minimum=0.0, maximum=1e3)
    omega_s: float = setting(MOTOR.omega_s, 'true Stribeck velocity', unit='rad/s', positive=True, maximum=1e3)

    def __post_init__(self):
        validate_fields(self)
        object.__setattr__(self, 'J', float(self.J))
        object.__setattr__(self, 'alpha', tuple(float(a) for a in self.alpha))
        object.__setattr__(self, 'omega_s', float(self.omega_s))

    @property
    def friction(self):
        """The Stribeck friction law of these parameters."""
        return StribeckFriction(*self.alpha, omega_s=self.omega_s)

    @property
    def static_friction(self):
        """The breakaway torque ``alpha0 + alpha1`` (N m)."""
        return self.alpha[0] + self.alpha[1]


def motor_eps_max(params, dt, torque_bound):
    """Eq. (6) for the motor: ``dt (|u|max + alpha0 + alpha1) / J`` (rad/s) for torques ``|u| <= torque_bound``."""
    return float(dt) * (abs(float(torque_bound)) + params.static_friction) / params.J


def motor_max_substep(params, torque_bound):
    """The longest Euler substep (s) that keeps the motor's Filippov band thin and its viscous term stable
    under torques ``|u| <= torque_bound`` (module docstring); ``inf`` when nothing limits it."""
    a0, a1, a2 = params.alpha
    reach = abs(float(torque_bound)) + a0 + a1                   # the largest |J dw/dt| near w = 0
    band = min(BAND_FRACTION * params.omega_s, BAND_LIMIT)
    longest = band * params.J / reach if reach > 0.0 else math.inf
    if a2 > 0.0:
        longest = min(longest, 0.5 * params.J / a2)
    return longest


def motor_filippov_system(params=MotorParameters(), dt=1e-4, **options):
    """The motor ``[theta, omega]`` on the general FilippovSystem; u = torque (scalar or (m,)).

    ``options`` go to FilippovSystem (eps, attraction_gain, on_singular).
    """
    J = params.J
    a0, a1, a2 = params.alpha
    inv_ws = 1.0 / params.omega_s

    def stribeck(omega):
        return a0 + a1 * np.exp(-np.square(omega * inv_ws))

    def f_orig(X, t, u):                                         # the omega < 0 side: sign(omega) = -1
        omega = X[1]
        return np.stack([omega, (u + stribeck(omega) - a2 * omega) / J])

    def jump(X, t, u):
        return np.stack([np.zeros(X.shape[1]), -2.0 * stribeck(X[1]) / J])

    surface = DiscontinuitySurface(
        sigma=lambda X: X[1].copy(),
        gradient=lambda X: np.stack([np.zeros(X.shape[1]), np.ones(X.shape[1])]),
        jump=jump, name='omega = 0')
    return FilippovSystem(f_orig, [surface], dt, **options)


class MotorPlant:
    """The simulated motor: state ``[theta, omega]``, torque held constant over each ``advance``.

    ``advance(torque, dt)`` takes ``ceil(dt / substep)`` equal Euler substeps of the Filippov field
    (band of eq. (6) from the held torque, deadbeat attraction C = 1/h), so a stuck motor has
    ``omega`` exactly at rounding level and its angle does not drift; more where the torque and a light
    rotor need shorter ones (:func:`motor_max_substep`, :meth:`substeps`).
    """

    def __init__(self, params=MotorParameters(), substep=PLANT_SUBSTEP.default):
        if not isinstance(params, MotorParameters):
            raise ValueError(f'params must be MotorParameters, got {type(params).__name__}')
        PLANT_SUBSTEP.validate(substep)
        self.params = params
        self.substep = float(substep)
        self.reset()

    def reset(self, theta=0.0, omega=0.0):
        """Restart at angle ``theta`` (rad) and velocity ``omega`` (rad/s), time 0 and zero torque."""
        theta, omega = float(theta), float(omega)
        if not (math.isfinite(theta) and math.isfinite(omega)):
            raise ValueError(f'reset state must be finite, got theta={theta!r}, omega={omega!r}')
        self._theta = theta
        self._omega = omega
        self._torque = 0.0
        self._last_h = self.substep
        self.time = 0.0

    @property
    def state(self):
        """(2,) array ``[theta, omega]`` (a copy)."""
        return np.array([self._theta, self._omega])

    @property
    def theta(self):
        """The angle (rad)."""
        return self._theta

    @property
    def omega(self):
        """The velocity (rad/s)."""
        return self._omega

    def _mu(self, omega, torque, s, eps):
        """Filippov weight of the omega > 0 side and whether the motor is sliding (stuck)."""
        if abs(omega) < eps and s != 0.0:
            mu = (torque + s - self.params.alpha[2] * omega) / (2.0 * s)
            if 0.0 <= mu <= 1.0:
                return mu, True
            return (1.0 if mu > 0.0 else 0.0), False
        return (1.0 if omega > 0.0 else 0.0 if omega < 0.0 else 0.5), False

    def substeps(self, dt, torque):
        """How many equal substeps ``advance`` takes over ``dt`` (s) under ``torque`` (N m); ``inf`` when
        that is beyond counting (a substep or a rotor absurdly small for ``dt``)."""
        count = max(dt / self.substep, dt / motor_max_substep(self.params, torque))
        if not count < 1e15:
            return math.inf
        return max(1, math.ceil(count - 1e-9))

    def advance(self, torque, dt):
        """Integrate over dt (s) with the torque (N m) held; returns the new state (2,)."""
        torque, dt = float(torque), float(dt)
        if not math.isfinite(torque):
            raise ValueError(f'torque must be finite, got {torque!r}')
        if not (math.isfinite(dt) and dt >= 0.0):
            raise ValueError(f'dt must be finite and >= 0, got {dt!r}')
        self._torque = torque
        if dt == 0.0:
            return self.state
        steps = self.substeps(dt, torque)
        if steps == math.inf:
            raise ValueError(f'dt {dt!r} needs more substeps than can be taken (J {self.params.J!r}, '
                             f'torque {torque!r}, substep {self.substep!r})')
        h = dt / steps
        self._last_h = h
        J = self.params.J
        a0, a1, a2 = self.params.alpha
        inv_ws = 1.0 / self.params.omega_s
        eps = h * (abs(torque) + abs(a0 + a1)) / J
        exp = math.exp
        theta, omega = self._theta, self._omega
        for _ in range(steps):
            r = omega * inv_ws
            s = a0 + a1 * exp(-(r * r))
            num = torque + s - a2 * omega
            if abs(omega) < eps and s != 0.0:
                mu = num / (2.0 * s)
                if 0.0 <= mu <= 1.0:                             # stuck: averaged field + attraction
                    acc = (num - 2.0 * s * mu) / J - omega / h
                else:                                            # breaks away / passes through
                    acc = (num - (2.0 * s if mu > 0.0 else 0.0)) / J
            else:                                                # slipping: eq. (29) on its side
                acc = (num - (2.0 * s if omega > 0.0 else 0.0 if omega < 0.0 else s)) / J
            theta += h * omega
            omega += h * acc
        self._theta, self._omega = theta, omega
        self.time += dt
        return self.state

    def friction_torque(self, torque=None):
        """Friction torque (N m) the Filippov field applies now under ``torque`` (default: the last held).

        Eq. (29) while slipping; while stuck the torque that holds the motor (``u - alpha2 omega``,
        i.e. ``u``) -- not eq. (29)'s zero at omega = 0.
        """
        torque = self._torque if torque is None else float(torque)
        a0, a1, a2 = self.params.alpha
        omega = self._omega
        s = a0 + a1 * math.exp(-(omega / self.params.omega_s) ** 2)
        eps = self._last_h * (abs(torque) + abs(a0 + a1)) / self.params.J
        mu, _ = self._mu(omega, torque, s, eps)
        return s * (2.0 * mu - 1.0) + a2 * omega
