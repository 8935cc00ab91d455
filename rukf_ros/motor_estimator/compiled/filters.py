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
from rukf_ros.estimation.iterated_window_ukf import TransitionSLR
from rukf_ros.estimation.linalg import NonFiniteEstimate, solve_lower, symmetrise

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

    def step(self, y, u=None, Q=None) -> GaussianEstimate:
        """The reference's ``step``, compiled where the kernels cover it (see the module docstring)."""
        taken = self._compiled_input(y, u)
        if taken is None or not self._kernels_take():
            return super().step(y, u, Q)
        self.step_motor(*taken, Q)
        return GaussianEstimate(self._mean, self._cov)

    def _kernels_take(self) -> bool:
        """Hook: whether the state lets the kernels take the step (the iterated filter's window may not)."""
        return True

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
        nh, h = self.n * self.horizon, self.horizon
        size = nh * (2 + nh + h) + h * (h + 1)
        # The window update of the last step lives in one of two buffers (the kernel writes the other, so a
        # refused step leaves the last one intact for window()).
        self._update_buffers = (np.zeros(size), np.zeros(size))
        self._update_index = 0

    def step_motor(self, y_value: float, torque: float, dt: float, Q=None) -> None:
        """``step(y, (torque, dt), Q)`` for a finite angle ``y_value``, torque and ``dt >= 0`` already checked."""
        process_cov = self._process_cov(Q)
        bounds = self.bounds
        mean, cov = self._writable_state()
        target = 1 - self._update_index
        (mean, cov, nis, innovation, chain_means, chain_covs, length, measurements, status,
         repairs) = kernels.rukf_step(
            mean, cov, self._chain_means, self._chain_covs, self._length, self._measurements,
            self._update_buffers[target], process_cov, torque, dt, y_value, self._constants, self._vectors)
        self.repair_count += int(repairs)
        if status != OK:
            self._raise_for(status, nis)
        self._update_index = target
        window = None
        if bounds is not None:
            M, S, cov_yx, factor_yy, white, window_mean = kernels.update_regions(self._update_buffers[target], self.n,
                                                                                length)
            window_bounds = self._window_bounds(length)
            if not feasible(window_mean, window_bounds):
                gain_root = solve_lower(factor_yy, cov_yx)
                window_cov = symmetrise(S - gain_root.T @ gain_root)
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
        self.__dict__['_given_update'] = None              # window() reads the update from the buffer
        self._update_source = (self._update_buffers[target], int(length))

    @property
    def _window_update(self):
        """The last step's window update (M, S, P_yx, factor of P_yy, white) as the reference keeps it: views of the
        update buffer, made when window() asks."""
        given = self.__dict__.get('_given_update')
        if given is not None:
            return given
        buffer, length = self._update_source
        return kernels.update_regions(buffer, self.n, length)[:5]

    @_window_update.setter
    def _window_update(self, value):
        self.__dict__['_given_update'] = value


def _window_attribute(name):
    """One of the reference's window attributes (``_prior``, ``_transitions``, ...) on the compiled iterated filter:
    read from the window buffer while the compiled steps own it, stored as given once other code (a reference
    step, a reset) sets it."""
    def get(self):
        if self.__dict__.get('_buffer_current'):
            return self._buffer_views()[name]
        return self.__dict__['_given' + name]

    def set(self, value):
        if self.__dict__.get('_buffer_current'):     # keep the others as they are before the buffer gives them up
            for other, current in self._buffer_views().items():
                self.__dict__['_given' + other] = current
            self.__dict__['_buffer_current'] = False
        self.__dict__['_given' + name] = value

    return property(get, set)


class CompiledIteratedUKF(_CompiledStep, IteratedWindowUKF):
    """``IteratedWindowUKF`` (the single-chain iterated window UKF) whose motor-model steps run compiled.

    The window state is held in two flat buffers the kernel alternates between (``kernels.WINDOW_REGIONS``); the
    reference's attributes (``_prior``, ``_transitions``, ``_inputs``, ``_measurements``, ``_length``) read from
    it, and setting them (as a reference step or ``reset`` does) hands the state back to them until the next
    compiled step packs it again.
    """

    _SCRATCH = IteratedWindowUKF._SCRATCH + ('_views',)   # (views of the buffers are rebuilt, not copied)

    def _allocate_scratch(self) -> None:
        super()._allocate_scratch()
        self._views = None

    _prior = _window_attribute('_prior')
    _transitions = _window_attribute('_transitions')
    _inputs = _window_attribute('_inputs')
    _measurements = _window_attribute('_measurements')
    _length = _window_attribute('_length')

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        from rukf_ros.motor_estimator.friction_estimator import batch_motor_inputs
        self._init_compiled(self.horizon, self.iterations, self._input_batch is not None)
        if self._input_batch not in (None, batch_motor_inputs):
            self._model = None                   # someone else's batching rule: the reference step applies it
        self._shapes = kernels.window_shapes(self.n, self.horizon)
        size = sum(int(np.prod(shape)) for shape in self._shapes)
        self._window_buffers = (np.zeros(size), np.zeros(size))
        self._window_out = np.zeros(self.n * self.horizon * (1 + self.n * self.horizon))
        self._source = 0
        self._views = None

    def _regions(self, buffer):
        regions, offset = {}, 0
        for name, shape in zip(kernels.WINDOW_REGIONS, self._shapes):
            size = int(np.prod(shape))
            regions[name] = buffer[offset:offset + size].reshape(shape)
            offset += size
        return regions

    def _buffer_views(self):
        """The reference's window attributes as views of the current buffer (built once per step)."""
        if self._views is None:
            r = self._regions(self._window_buffers[self._source])
            length = self.__dict__['_buffer_length']
            self._views = {
                '_prior': (r['prior_mean'], r['prior_cov']),
                '_transitions': TransitionSLR(r['slopes'][:length], r['image_means'][:length], r['points'][:length],
                                              r['noises'][:length], r['step_covs'][:length]),
                '_inputs': list(zip(r['torques'][:length].tolist(), r['dts'][:length].tolist())),
                '_measurements': r['measurements'][:length],
                '_length': length}
        return self._views

    def _take_over(self) -> bool:
        """Pack the window as the reference attributes hold it into the buffer the next step reads; False when an
        input in it is not one the kernels take."""
        if self.__dict__.get('_buffer_current'):
            return True
        pairs = [_motor_input(u, self._fx.dt) for u in self._inputs]
        if any(pair is None for pair in pairs):
            return False
        length = len(pairs)
        target = 1 - self._source
        r = self._regions(self._window_buffers[target])
        (r['prior_mean'][:], r['prior_cov'][:]) = self._prior
        slopes, image_means, points, noises, step_covs = self._transitions
        for name, values in (('slopes', slopes), ('image_means', image_means), ('points', points),
                             ('noises', noises), ('step_covs', step_covs)):
            r[name][:length] = values
        if length:
            r['torques'][:length], r['dts'][:length] = np.array(pairs, dtype=float).T
        r['measurements'][:length] = self._measurements
        self._source = target
        self.__dict__['_buffer_length'] = length
        self.__dict__['_buffer_current'] = True
        self._views = None
        return True

    def _kernels_take(self) -> bool:
        return self._take_over()

    def step_motor(self, y_value: float, torque: float, dt: float, Q=None) -> None:
        """``step(y, (torque, dt), Q)`` for a finite angle ``y_value``, torque and ``dt >= 0`` already checked."""
        if not self._take_over():     # inputs the kernels do not take are in the window: the reference step
            super().step(np.array([y_value]), (torque, dt), Q)
            return
        process_cov = self._process_cov(Q)
        mean, cov = self._writable_state()
        source = self._source
        mean, cov, nis, innovation, length, needs_projection, status, repairs = kernels.irukf_step(
            mean, cov, self._window_buffers[source], self._window_buffers[1 - source], self.__dict__['_buffer_length'],
            self._window_out, process_cov, torque, dt, y_value, self._constants, self._vectors)
        self.repair_count += int(repairs)
        if status != OK:
            self._raise_for(status, nis)
        window = None
        if needs_projection:
            size = self.n * length
            window_means = self._window_out[:size].copy()
            offset = self.n * self.horizon
            window_cov = self._window_out[offset:offset + size * size].reshape(size, size).copy()
            projected = self._project(window_means, window_cov, self._window_bounds(length)).reshape(length, self.n)
            projected.flags.writeable = False
            window_cov.flags.writeable = False
            window = WindowEstimate(projected, window_cov)
            mean = projected[-1].copy()
        self._commit(mean, cov, nis, np.array([innovation]))
        self._source = 1 - source
        self.__dict__['_buffer_length'] = int(length)
        self._views = None
        self._window = window
