"""The three filters with their motor-model step compiled: drop-in subclasses of the numpy reference classes.

``CompiledUKF``, ``CompiledRUKF`` and ``CompiledIteratedUKF`` keep everything of ``UnscentedKalmanFilter``,
``RecedingHorizonUKF`` and ``IteratedWindowUKF`` -- the constructor's checks, the state and its representation,
``reset``, ``set_noise``, ``window()``, the bound projection -- and replace only the arithmetic of ``step()`` by
one call of a compiled kernel (``kernels.py``) when the step is one the kernels cover:

- ``fx`` is a ``MotorProcessModel`` and the measurement is ``measurement_matrix`` = its first state (p = 1);
- ``u`` is a torque (a real number) or ``(torque, dt)`` with a finite ``dt >= 0``;
- for the iterated filter, ``input_batch`` is None or ``batch_motor_inputs``.

Anything else (a user's own ``fx``/``hx``, another input) runs the reference step, on the same state: the two
paths can alternate from step to step. The tests hold both to 1e-10 on every output (means, covariances,
windows, NIS, innovations, repairs, gate decisions). The bound projection itself stays the reference's
``project_mean`` (it runs only while a bound is active).
"""
import math

import numpy as np

from rukf_ros.dynamics.process_model import MotorProcessModel
from rukf_ros.estimation import IteratedWindowUKF, RecedingHorizonUKF, UnscentedKalmanFilter
from rukf_ros.estimation.filter_base import REPRESENTABLE_NIS, OutlierRejected, feasible
from rukf_ros.estimation.gaussian import GaussianEstimate, WindowEstimate
from rukf_ros.estimation.linalg import NonFiniteEstimate, solve_lower

from . import kernels
from .algebra import COVARIANCE_NOT_FINITE, GATED, IMAGE_NOT_FINITE, MEAN_NOT_FINITE, OK, STATE_NOT_FINITE
from .motor_field import model_constants

__all__ = ['CompiledIteratedUKF', 'CompiledRUKF', 'CompiledUKF']


def _motor_input(u, nominal_dt):
    """``(torque, dt)`` of a motor input the kernels take, or None (the reference step then runs)."""
    if type(u) is tuple:
        if len(u) != 2:
            return None
        torque, dt = u
    else:
        torque, dt = u, nominal_dt
    if isinstance(torque, bool) or not isinstance(torque, (float, int)) or not isinstance(dt, (float, int)):
        return None
    torque, dt = float(torque), float(dt)
    if not (math.isfinite(torque) and math.isfinite(dt) and dt >= 0.0):
        return None
    return torque, dt


class _CompiledStep:
    """What the three compiled filters share: whether the kernels cover this filter, and the status -> exception
    map. Mixed in before the reference class."""

    def _init_compiled(self, horizon=1, iterations=1, batch_dt=False) -> None:
        fx = self._fx
        covered = (isinstance(fx, MotorProcessModel) and self.p == 1 and self._picked_states is not None
                   and int(self._picked_states[0]) == 0)
        self._model = model_constants(fx) if covered else None
        points = self._points
        constants = np.zeros(kernels.CONSTANTS)
        constants[kernels.SCALE] = points.scale
        constants[kernels.REFERENCE_VARIANCE] = self._reference_variance
        if covered:
            J, max_substep, neg_inv_ws2, omega_row, log_omega_s = self._model
            constants[[kernels.J_, kernels.MAX_SUBSTEP, kernels.NEG_INV_WS2, kernels.OMEGA_ROW,
                       kernels.LOG_OMEGA_S]] = J, max_substep, neg_inv_ws2, omega_row, log_omega_s
        constants[[kernels.HORIZON, kernels.ITERATIONS, kernels.BATCH_DT]] = horizon, iterations, batch_dt
        constants[kernels.BOUNDED] = self.bounds is not None
        vectors = np.zeros((4, points.num_points))
        vectors[0], vectors[1] = points.wm, points.wc
        if self.bounds is not None:
            vectors[2, :self.n], vectors[3, :self.n] = self.bounds.lower, self.bounds.upper
        self._constants, self._vectors = constants, vectors
        self._update_constants()

    def _update_constants(self) -> None:
        """The values that may change between steps: R (``set_noise``) and the NIS gate."""
        constants = getattr(self, '_constants', None)
        if constants is not None:
            constants[kernels.R_] = self._R[0, 0]
            # The kernels gate at the stricter of the user's gate and the representable NIS (the message says which).
            gate = REPRESENTABLE_NIS if self._nis_gate is None else min(self._nis_gate, REPRESENTABLE_NIS)
            constants[kernels.NIS_GATE] = gate

    @property
    def nis_gate(self):
        """The NIS gate (None: off); settable at any time, as on the reference filters."""
        return self._nis_gate

    @nis_gate.setter
    def nis_gate(self, value):
        self._nis_gate = value
        self._update_constants()

    def _noise_changed(self) -> None:
        super()._noise_changed()
        self._update_constants()

    def _commit(self, mean, cov, nis, innovation) -> None:
        # The kernels take the writable arrays (numba's fast argument path); users get read-only views of them.
        self._state = (mean, cov)
        mean, cov = mean.view(), cov.view()
        super()._commit(mean, cov, nis, innovation)

    def _writable_state(self):
        mean, cov = self._state
        if not (mean.flags.writeable and cov.flags.writeable):
            mean, cov = mean.copy(), cov.copy()
            self._state = (mean, cov)
        return mean, cov

    @property
    def compiled(self) -> bool:
        """Whether this filter's model and measurement are the ones the compiled kernels cover."""
        return self._model is not None

    def _compiled_input(self, y, u):
        """``(y as a float, torque, dt)`` when the kernels take this step, else None."""
        if self._model is None:
            return None
        motor = _motor_input(u, self._fx.dt)
        if motor is None:
            return None
        return (float(self._measurement(y)[0]),) + motor

    def _raise_for(self, status, nis) -> None:
        if status == STATE_NOT_FINITE:
            raise ValueError('X contains NaN/Inf')
        if status == IMAGE_NOT_FINITE:
            raise ValueError('fx returned NaN or Inf')
        if status == COVARIANCE_NOT_FINITE:
            raise NonFiniteEstimate('covariance is not finite; it cannot be repaired')
        if status == MEAN_NOT_FINITE:
            raise NonFiniteEstimate('the updated mean is not finite; the step is refused')
        if status == GATED:
            self._gate(nis)             # the reference's message (the user's gate, or the representable NIS)
            raise OutlierRejected(f'y rejected: NIS {nis:.3g}')   # (unreachable: the kernel gated on the same test)


class CompiledUKF(_CompiledStep, UnscentedKalmanFilter):
    """``UnscentedKalmanFilter`` whose motor-model steps run compiled (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._init_compiled()

    def step(self, y, u=None, Q=None) -> GaussianEstimate:
        taken = self._compiled_input(y, u)
        if taken is None:
            return super().step(y, u, Q)
        self.step_motor(*taken, Q)
        return GaussianEstimate(self._mean, self._cov)

    def step_motor(self, y_value: float, torque: float, dt: float, Q=None) -> None:
        """``step(y, (torque, dt), Q)`` for a finite angle ``y_value``, torque and ``dt >= 0`` already checked."""
        process_cov = self._process_cov(Q)
        mean, cov = self._writable_state()
        mean, cov, nis, innovation, status, repairs = kernels.ukf_step(
            mean, cov, process_cov, torque, dt, y_value, self._constants, self._vectors)
        self.repair_count += int(repairs)
        if status != OK:
            self._raise_for(status, nis)
        bounds = self.bounds
        if bounds is not None and not feasible(mean, bounds):
            mean = self._project(mean, cov, bounds)
        self._commit(mean, cov, nis, np.array([innovation]))


class CompiledRUKF(_CompiledStep, RecedingHorizonUKF):
    """``RecedingHorizonUKF`` (the paper's RUKF) whose motor-model steps run compiled."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._init_compiled(self.horizon)

    def step(self, y, u=None, Q=None) -> GaussianEstimate:
        taken = self._compiled_input(y, u)
        if taken is None:
            return super().step(y, u, Q)
        self.step_motor(*taken, Q)
        return GaussianEstimate(self._mean, self._cov)

    def step_motor(self, y_value: float, torque: float, dt: float, Q=None) -> None:
        """``step(y, (torque, dt), Q)`` for a finite angle ``y_value``, torque and ``dt >= 0`` already checked."""
        process_cov = self._process_cov(Q)
        bounds = self.bounds
        mean, cov = self._writable_state()
        (mean, cov, nis, innovation, chain_means, chain_covs, length, measurements, M, S, cov_yx, factor_yy, white,
         window_mean, status, repairs) = kernels.rukf_step(
            mean, cov, self._chain_means, self._chain_covs, self._length, self._measurements, process_cov, torque, dt,
            y_value, self._constants, self._vectors)
        self.repair_count += int(repairs)
        if status != OK:
            self._raise_for(status, nis)
        window = None
        if bounds is not None:
            window_bounds = self._window_bounds(length)
            if not feasible(window_mean, window_bounds):
                gain_root = solve_lower(factor_yy, cov_yx)
                window_cov = S - gain_root.T @ gain_root
                window_cov = 0.5 * (window_cov + window_cov.T)
                window_means = self._project(window_mean, window_cov, window_bounds).reshape(length, self.n)
                window_means.flags.writeable = False
                window_cov.flags.writeable = False
                window = WindowEstimate(window_means, window_cov)
                mean = window_means[-1].copy()
        self._commit(mean, cov, nis, np.array([innovation]))
        self._chain_means, self._chain_covs = chain_means, chain_covs
        self._measurements = measurements
        self._length = int(length)
        self._window = window
        self._window_update = (M, S, cov_yx, factor_yy, white)


class CompiledIteratedUKF(_CompiledStep, IteratedWindowUKF):
    """``IteratedWindowUKF`` (the single-chain iterated window UKF) whose motor-model steps run compiled."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from rukf_ros.motor_estimator.friction_estimator import batch_motor_inputs
        self._init_compiled(self.horizon, self.iterations, self._input_batch is not None)
        if self._input_batch not in (None, batch_motor_inputs):
            self._model = None                   # someone else's batching rule: the reference step applies it
        self._input_arrays = (None, None, None)  # (the inputs list they were read from, torques (L,), dts (L,))

    def _window_inputs(self):
        """Torques and intervals (L,) of the window's inputs, read from ``self._inputs`` once per list."""
        source, torques, dts = self._input_arrays
        if source is not self._inputs:
            pairs = [_motor_input(u, self._fx.dt) for u in self._inputs]
            if any(pair is None for pair in pairs):
                return None
            values = np.array(pairs, dtype=float).reshape(-1, 2)
            torques, dts = values[:, 0].copy(), values[:, 1].copy()
        return torques, dts

    def step(self, y, u=None, Q=None) -> GaussianEstimate:
        taken = self._compiled_input(y, u)
        if taken is None or self._window_inputs() is None:
            return super().step(y, u, Q)
        self.step_motor(*taken, Q)
        return GaussianEstimate(self._mean, self._cov)

    def step_motor(self, y_value: float, torque: float, dt: float, Q=None) -> None:
        """``step(y, (torque, dt), Q)`` for a finite angle ``y_value``, torque and ``dt >= 0`` already checked."""
        window_inputs = self._window_inputs()
        if window_inputs is None:     # inputs the kernels do not take are in the window: the reference step
            super().step(np.array([y_value]), (torque, dt), Q)
            return
        torques, dts = window_inputs
        process_cov = self._process_cov(Q)
        prior_mean, prior_cov = self._prior
        if not (prior_mean.flags.writeable and prior_cov.flags.writeable):   # (the committed views at a start)
            prior_mean, prior_cov = prior_mean.copy(), prior_cov.copy()
        slopes, image_means, points, noises, step_covs = self._transitions
        mean, cov = self._writable_state()
        (mean, cov, nis, innovation, prior_mean, prior_cov, slopes, image_means, points, noises, step_covs, torques,
         dts, measurements, needs_projection, window_means, window_cov, status, repairs) = kernels.irukf_step(
            mean, cov, prior_mean, prior_cov, slopes, image_means, points, noises, step_covs, torques, dts,
            self._measurements, process_cov, torque, dt, y_value, self._constants, self._vectors)
        self.repair_count += int(repairs)
        if status != OK:
            self._raise_for(status, nis)
        window = None
        length = measurements.shape[0]
        if needs_projection:
            projected = self._project(window_means, window_cov, self._window_bounds(length)).reshape(length, self.n)
            projected.flags.writeable = False
            window_cov.flags.writeable = False
            window = WindowEstimate(projected, window_cov)
            mean = projected[-1].copy()
        inputs = self._inputs[1:] if len(self._inputs) == self.horizon else self._inputs
        inputs = inputs + [(torque, dt)]
        self._commit(mean, cov, nis, np.array([innovation]))
        self._prior = (prior_mean, prior_cov)
        self._transitions = (slopes, image_means, points, noises, step_covs)
        self._inputs, self._measurements = inputs, measurements
        self._input_arrays = (inputs, torques, dts)
        self._length = length
        self._window = window
