"""Online friction estimator: the ONE place where filter, process model and noise settings meet.

State ``x = [theta, omega, alpha0, alpha1, alpha2]`` (rad, rad/s, N m, N m, N m s/rad), measured by the
encoder angle; with ``estimate_omega_s`` also ``log omega_s`` (the Stribeck velocity, estimated as its
logarithm so that it stays positive; ``omega_s`` is then its initial value). Each
:meth:`FrictionEstimator.step` takes one encoder sample and the torque applied since the previous sample
(zero-order hold), predicts over the stamp difference (the process model sub-steps long gaps), with the
process noise ``Q(dt)`` of that interval, and updates with the angle.

The offline closed loop (``closed_loop.py``), the ROS estimator node and ``rukf-bag replay`` all build
their estimator from a :class:`FrictionEstimatorConfig`; its defaults are the settings used in the paper
report (docs/paper_report/report.md), the same for every filter.
"""
import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from rukf_ros.control.law import stribeck_torque
from rukf_ros.dynamics.motor_constants import BIASED_OMEGA_S, MOTOR
from rukf_ros.dynamics.process_model import LOG_OMEGA_S_LIMIT, MotorProcessModel
from rukf_ros.estimation.constraints import Bounds
from rukf_ros.motor_estimator.bound_escape import BoundEscape
from rukf_ros.motor_estimator.compiled import BACKENDS, filter_classes
from rukf_ros.motor_estimator.noise_adaptation import alpha_noise_adaptation
from rukf_ros.motor_estimator.parameter_memory import ParameterMemory, clipped_variances
from rukf_ros.settings import setting, validate_fields

#: The filters: 'ukf' the UKF; 'rukf' the paper's receding-horizon UKF (window k restarts from the filtered
#: estimate of k - h: h interleaved recursions); 'irukf' the single-chain iterated window UKF (one
#: recursion; the window relinearises, ``iterations`` passes; iterations = 1 is the UKF).
ESTIMATORS = ('ukf', 'rukf', 'irukf')
#: The shortest bound-escape trial (s): one is scored over its second half, which must hold samples to score.
MIN_ESCAPE_TRIAL = 1.0

#: Settings :meth:`FrictionEstimator.retune` may change at runtime (noise levels only).
NOISE_SETTINGS = ('measurement_variance', 'angle_noise_density', 'velocity_noise_density', 'alpha_noise_density',
                  'log_omega_s_noise_density')
STATE_NAMES = ('theta', 'omega', 'alpha0', 'alpha1', 'alpha2')


class EstimateRow(NamedTuple):
    """One estimate as :meth:`FrictionEstimator.step_values` gives it: FrictionEstimate's numbers as 12 floats,
    ``alpha``/``alpha_std`` spread over three fields each (rad, rad/s, N m; N m s/rad for alpha2). A tuple, so a
    sequence of rows is an array (T, 12) in ``ESTIMATE_COLUMNS`` order."""

    theta: float
    omega: float
    friction_torque: float
    theta_std: float
    omega_std: float
    friction_std: float
    alpha0: float
    alpha1: float
    alpha2: float
    alpha0_std: float
    alpha1_std: float
    alpha2_std: float

    @property
    def alpha(self) -> tuple[float, float, float]:
        """``(alpha0, alpha1, alpha2)`` (N m, N m, N m s/rad)."""
        return self[6:9]

    @property
    def alpha_std(self) -> tuple[float, float, float]:
        """The standard deviations of ``alpha``, same units."""
        return self[9:12]


#: Columns of :meth:`FrictionEstimator.step_values` / :meth:`FrictionEstimator.run` (the fields of EstimateRow).
ESTIMATE_COLUMNS = EstimateRow._fields


@dataclass(frozen=True)
class FrictionEstimatorConfig:
    """Estimator settings (SI units). Validated on construction; bad values raise ``ValueError`` naming
    the field.

    Noise model: the angle, velocity and each friction parameter receive white noise of the given
    spectral densities, so ``Q(dt)`` grows with the sample interval (the process model's
    ``process_noise(dt)``). ``measurement_variance`` defaults to the encoder quantisation variance
    ``(2 pi / counts_per_rev)^2 / 12``.

    Each field is declared once with its default, description and the range offered to users
    (:func:`rukf_ros.settings.setting`); the estimator node's parameters are generated
    from them.
    """

    estimator: str = setting('irukf', 'filter: irukf (single-chain iterated window UKF over the last horizon '
                             'samples, the best tracking in the report), rukf (the paper\'s receding-horizon UKF: '
                             'horizon interleaved recursions) or ukf', choices=ESTIMATORS)
    backend: str = setting('compiled', 'how the filter runs: compiled (numba kernels of the motor model; the numpy '
                           'path where numba is missing) or reference (the numpy code the compiled path is tested '
                           'against, to 1e-10)', choices=BACKENDS)
    horizon: int = setting(4, 'window length h in samples (rukf, irukf)', minimum=1, maximum=16)
    iterations: int = setting(2, 'passes M over the window per sample (irukf; 1 = the UKF)', minimum=1, maximum=5)
    # With omega_s estimated the basis can fit the friction without negative alphas, and a negative alpha1 opens
    # families of fits (a Stribeck dip at a large omega_s) that trap the estimate (bound_escape.py): always on then.
    constrain_alpha: bool = setting(False, 'keep the friction estimates alpha0, alpha1, alpha2 >= 0: the published '
                                    'estimate is the most probable non-negative point of the posterior (rukf, '
                                    'irukf: of the whole window; ukf: also clips sigma points before the model); '
                                    'always on with estimate_omega_s')
    J: float = setting(MOTOR.J, 'model moment of inertia', unit='kg m^2', positive=True, maximum=1e3)
    omega_s: float = setting(MOTOR.omega_s, "Stribeck velocity of the estimator's friction basis: "
                             f'{MOTOR.omega_s} unbiased, {BIASED_OMEGA_S} biased; with estimate_omega_s the initial '
                             'estimate', unit='rad/s', positive=True, maximum=1e3)
    estimate_omega_s: bool = setting(False, 'estimate the Stribeck velocity too (state log omega_s); false: omega_s '
                                     'is held fixed')
    # ln(2.4 / 0.01) = 5.5: a prior std of 2.75 puts the true 2.4 two standard deviations from the biased start.
    log_omega_s_std: float = setting(2.75, 'initial std of log omega_s (estimate_omega_s; 2.75 puts a 240-fold '
                                     'error at 2 std)', positive=True, maximum=20.0)
    log_omega_s_noise_density: float = setting(1e-3, 'random-walk rate of log omega_s when estimate_omega_s is on',
                                               unit='1/s', minimum=0.0, maximum=1e3, runtime=True)
    # What holds the variances up where the data say nothing about omega_s (docs/algorithms.md, "The Stribeck
    # velocity's memory"): 10 s is several passes of the task's velocity through the Stribeck range.
    log_omega_s_memory: float = setting(10.0, 'the variances of log omega_s and the alphas are kept at or above '
                                        'what the prior and the last this many seconds of data support, and their '
                                        'means return toward the prior as that information is forgotten, so that '
                                        'where the data say nothing of them (omega_s at a bound, or far from the '
                                        'velocities seen) the estimate is not held (with estimate_omega_s); 0 = off',
                                        unit='s', minimum=0.0, maximum=1e4)
    # A bound is a plateau of the likelihood that a filter does not leave on its own (bound_escape.py).
    omega_s_escape_trial: float = setting(10.0, 'when omega_s_hat has sat at a bound this long, a second estimator '
                                          'restarted off the bound runs beside it this long and takes over if its '
                                          'innovations are more likely (with estimate_omega_s; 0 = off, else '
                                          f'>= {MIN_ESCAPE_TRIAL:g})',
                                          unit='s', minimum=0.0, maximum=1e4)
    # The estimate is kept within physical limits whenever it is estimated (as the alphas are with constrain_alpha):
    # a Stribeck velocity of 1 mrad/s .. 100 rad/s covers motors and joints; outside, the data say nothing about it.
    # (The offered ranges do not overlap the other bound's default, so that each can be set on its own.)
    omega_s_min: float = setting(1e-3, 'lower bound of the estimated Stribeck velocity when estimate_omega_s is on',
                                 unit='rad/s', positive=True, maximum=1e2)
    omega_s_max: float = setting(1e2, 'upper bound of the estimated Stribeck velocity when estimate_omega_s is on',
                                 unit='rad/s', minimum=1e-3, maximum=1e3)
    dt: float = setting(1e-3, 'nominal sample time, used for the first sample', unit='s', positive=True, maximum=1.0)
    max_substep: float = setting(1e-3, 'process-model integration step over long intervals', unit='s',
                                 positive=True, maximum=1.0)
    counts_per_rev: int = setting(MOTOR.counts_per_rev, 'encoder counts per revolution (sets the default measurement '
                                  'variance)', minimum=1, maximum=1 << 30)
    measurement_variance: float | None = setting(
        None, 'angle measurement variance; 0 = the encoder quantisation variance '
        '(2 pi / counts_per_rev)^2 / 12', unit='rad^2', minimum=0.0, maximum=1e3, runtime=True, none_as=0.0)
    angle_noise_density: float = setting(1e-8, 'process noise spectral density of the angle', unit='rad^2/s',
                                         minimum=0.0, maximum=1e6, runtime=True)
    velocity_noise_density: float = setting(1e-2, 'process noise spectral density of the velocity, '
                                            'as white noise on d omega / dt', unit='(rad/s)^2/s',
                                            minimum=0.0, maximum=1e6, runtime=True)
    alpha_noise_density: tuple[float, float, float] = setting(
        (1e-4, 1e-4, 1e-6), 'process noise spectral densities of alpha0, alpha1, alpha2 ((N m)^2/s, '
        '(N m)^2/s, (N m s)^2/s)', minimum=0.0, maximum=1e6, runtime=True)
    # What gives the friction estimates the bandwidth a wrong friction basis needs, and only then
    # (noise_adaptation.py; docs/algorithms.md, "Friction-parameter bandwidth from the innovations").
    alpha_noise_adaptation: float = setting(10.0, 'time constant of the alpha process noise adaptation: the alpha '
                                            'noise densities are scaled up while the innovations are larger than '
                                            'the filter predicts (running mean NIS above 1) and back to the '
                                            'configured ones while they are not (0 = off)', unit='s',
                                            minimum=0.0, maximum=1e4)
    alpha_noise_max_scale: float = setting(1000.0, 'largest factor the adaptation applies to the alpha process noise '
                                           '(alpha_noise_adaptation)', minimum=1.0, maximum=1e6)
    initial_theta: float = setting(0.0, 'initial angle estimate', unit='rad', minimum=-1e6, maximum=1e6)
    initial_omega: float = setting(0.0, 'initial velocity estimate', unit='rad/s', minimum=-1e4, maximum=1e4)
    initial_alpha: tuple[float, float, float] = setting(
        tuple(a / 2 for a in MOTOR.alpha), 'initial friction parameter estimate [alpha0, alpha1, alpha2] (half '
        f'the true {list(MOTOR.alpha)})', minimum=-1e3, maximum=1e3)
    initial_std: tuple[float, float, float, float, float] = setting(
        (0.01, 0.1, 0.3, 0.2, 0.02), 'initial std of [theta, omega, alpha0, alpha1, alpha2]', positive=True,
        maximum=1e6)
    sigma_alpha: float = setting(1.0, 'sigma-point spread alpha (Merwe scaled set)', positive=True, maximum=10.0)
    sigma_beta: float = setting(2.0, 'sigma-point beta (Merwe scaled set)', minimum=0.0, maximum=10.0)
    sigma_kappa: float = setting(0.0, 'sigma-point kappa (Merwe scaled set)', minimum=-100.0, maximum=100.0)

    def __post_init__(self):
        validate_fields(self)      # type, range, choices and length of every field, from its setting(...)
        # What the declarations cannot say: the written 0 means None, so a config never holds it, and the rules
        # between fields.
        if self.measurement_variance is not None and self.measurement_variance <= 0:
            raise ValueError(f'measurement_variance must be > 0 (or None), got {self.measurement_variance!r}')
        if 0.0 < self.omega_s_escape_trial < MIN_ESCAPE_TRIAL:   # scored over its second half: needs samples
            raise ValueError(f'omega_s_escape_trial: must be 0 (off) or >= {MIN_ESCAPE_TRIAL:g} s '
                             f'(got {self.omega_s_escape_trial!r})')
        if self.omega_s_min > self.omega_s_max:
            raise ValueError(f'omega_s_min ({self.omega_s_min!r}) must not exceed omega_s_max ({self.omega_s_max!r})')
        if self.estimate_omega_s and not self.omega_s_min <= self.omega_s <= self.omega_s_max:
            raise ValueError(f'omega_s (the initial estimate, {self.omega_s!r}) must lie within [omega_s_min, '
                             f'omega_s_max] = [{self.omega_s_min!r}, {self.omega_s_max!r}]')
        for name in ('alpha_noise_density', 'initial_alpha', 'initial_std'):   # lists and arrays are kept as tuples
            object.__setattr__(self, name, tuple(float(x) for x in getattr(self, name)))

    @property
    def alphas_constrained(self) -> bool:
        """Whether alpha0..2 are kept >= 0: ``constrain_alpha``, or always with ``estimate_omega_s``."""
        return self.constrain_alpha or self.estimate_omega_s

    @property
    def resolution(self) -> float:
        """Encoder resolution (rad per count)."""
        return 2.0 * math.pi / self.counts_per_rev

    @property
    def R(self) -> float:
        """Measurement noise variance (rad^2)."""
        if self.measurement_variance is not None:
            return float(self.measurement_variance)
        return self.resolution ** 2 / 12.0

    @classmethod
    def from_mapping(cls, mapping: Mapping, **overrides) -> 'FrictionEstimatorConfig':
        """Build from a plain dict (e.g. ROS parameters). Unknown keys raise ``ValueError`` naming them;
        lists become tuples; values are validated as in the constructor."""
        if not isinstance(mapping, Mapping):
            raise ValueError(f'expected a mapping of estimator settings, got {type(mapping).__name__}')
        merged = dict(mapping)
        merged.update(overrides)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(str(k) for k in merged if k not in known)
        if unknown:
            raise ValueError(f'unknown estimator setting(s): {", ".join(unknown)} '
                             f'(known: {", ".join(sorted(known))})')
        clean: dict[str, Any] = {k: (tuple(v) if isinstance(v, (list, np.ndarray)) else v) for k, v in merged.items()}
        estimator = clean.get('estimator')
        if isinstance(estimator, str):
            clean['estimator'] = estimator.lower()
        return cls(**clean)

    def to_mapping(self) -> dict:
        """Plain dict of the settings (tuples as lists), the inverse of :meth:`from_mapping`."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(self).items()}

    def replace(self, **changes) -> 'FrictionEstimatorConfig':
        """A copy with ``changes`` applied (and validated)."""
        return dataclasses.replace(self, **changes)

    @property
    def layout(self) -> str:
        """The process model's state layout: 5 states, or 6 with log omega_s."""
        return 'theta_omega_alpha_log_omega_s' if self.estimate_omega_s else 'theta_omega_alpha'


@dataclass(frozen=True)
class FrictionEstimate:
    """Filtered estimate answering the encoder sample stamped ``stamp``.

    ``friction_torque`` is ``F_f(omega_hat; alpha_hat)`` with the estimator's Stribeck velocity (what the
    controller compensates); ``friction_std`` its spread under the posterior of ``[omega, alpha]``
    (see :func:`friction_torque_std`). ``alpha``/``alpha_std`` have shape (3,). ``omega_s`` is the Stribeck
    velocity used (the fixed setting, or the estimate ``exp(log omega_s mean)``), ``omega_s_std`` its first-order
    std (0 when fixed); ``None`` in estimates built without them.
    """

    stamp: float
    theta: float
    omega: float
    friction_torque: float
    alpha: np.ndarray
    theta_std: float
    omega_std: float
    friction_std: float
    alpha_std: np.ndarray
    nis: float
    repair_count: int
    omega_s: float | None = None
    omega_s_std: float | None = None


class FrictionEstimator:
    """UKF, paper RUKF or iterated window UKF on the motor-with-friction process model, fed encoder angle
    and applied torque.

    Usage::

        est = FrictionEstimator(FrictionEstimatorConfig(estimator='rukf', horizon=4))
        e = est.step(t, encoder_angle, torque_applied_since_previous_sample)
    """

    def __init__(self, config: FrictionEstimatorConfig | None = None):
        self.config = config if config is not None else FrictionEstimatorConfig()
        if not isinstance(self.config, FrictionEstimatorConfig):
            raise ValueError(f'config must be a FrictionEstimatorConfig, got {type(self.config).__name__}')
        c = self.config
        self.process_model = MotorProcessModel(
            J=c.J, omega_s=c.omega_s, dt=c.dt, max_substep=c.max_substep, layout=c.layout, **_noise_kwargs(c))
        # The model Q(dt) is computed from (a process model with the current noise densities; retune()
        # replaces it, the dynamics stay the filter's fx).
        self._noise_model = self.process_model
        self._R = np.array([[c.R]])
        self._x0 = np.array([c.initial_theta, c.initial_omega, *c.initial_alpha])
        self._P0 = np.diag(np.square(c.initial_std))
        if c.estimate_omega_s:
            self._x0, self._P0 = _with_log_omega_s(self._x0, self._P0, c)
        self._Q_nominal = self._noise_model.process_noise(c.dt)
        # The encoder measurement is linear (the angle): the filters' closed-form update, exact.
        common = dict(fx=self.process_model, measurement_matrix=self.process_model.measurement_matrix,
                      Q=self._Q_nominal, R=self._R, x0=self._x0, P0=self._P0,
                      alpha=c.sigma_alpha, beta=c.sigma_beta, kappa=c.sigma_kappa,
                      bounds=state_bounds(c))
        filters = filter_classes(c.backend)
        if c.estimator == 'rukf':
            self.filter = filters['rukf'](horizon=c.horizon, **common)
        elif c.estimator == 'irukf':
            self.filter = filters['irukf'](horizon=c.horizon, iterations=c.iterations,
                                           input_batch=batch_motor_inputs, **common)
        else:
            self.filter = filters['ukf'](**common)
        self._last_stamp = None
        self._last_dt: float | None = None
        self._last_Q = None
        self.steps = 0
        # log omega_s and the alphas (alpha1, which omega_s hides when it is far from the velocities seen and which
        # hides omega_s when near 0; all of them where the model predicts the motor stuck) are never held where
        # the data say nothing about them: their variance and mean return to the prior's (parameter_memory.py).
        self.omega_s_memory = None
        if c.estimate_omega_s and c.log_omega_s_memory > 0:
            indices = [2, 3, 4, 5]
            self.omega_s_memory = ParameterMemory(indices, c.log_omega_s_memory, np.diag(self._P0)[indices],
                                                  self._x0[indices])
            self._reset_memory()
        self.alpha_noise_adaptation = alpha_noise_adaptation(c.alpha_noise_adaptation, c.alpha_noise_max_scale)
        self.bound_escape = None
        if c.estimate_omega_s and c.omega_s_escape_trial > 0:
            bounds = (math.log(c.omega_s_min), math.log(c.omega_s_max))
            self.bound_escape = BoundEscape(self._challenger, bounds, self._x0, self._P0,
                                            dwell=c.omega_s_escape_trial, trial=c.omega_s_escape_trial)
        # The compiled backend's published row, when the filter runs compiled (else the Python formulas below).
        self._compiled_row = None
        if getattr(self.filter, 'compiled', False):
            from rukf_ros.motor_estimator.compiled.kernels import published_row
            self._compiled_row = published_row

    def reset(self, x0=None, P0=None) -> None:
        """Back to the configured initial estimate, or to ``x0`` (5,), ``P0`` (5, 5) if given (a
        re-initialisation from the data, :mod:`rukf_ros.motor_estimator.input_rules`); the next sample
        is treated as the first (predicted over the nominal ``dt`` from it). With ``estimate_omega_s`` a 5-state
        ``x0``/``P0`` gets the configured initial log omega_s and its prior appended (or give 6, 6 x 6)."""
        if self.config.estimate_omega_s and x0 is not None and P0 is not None and np.shape(x0) == (5,):
            x0, P0 = _with_log_omega_s(np.asarray(x0, dtype=float), np.asarray(P0, dtype=float), self.config)
        self.filter.reset(x0=self._x0 if x0 is None else x0, P0=self._P0 if P0 is None else P0)
        self._last_stamp = None
        self.steps = 0
        self._reset_memory()
        if self.alpha_noise_adaptation is not None:
            self.alpha_noise_adaptation.reset()
        if self.bound_escape is not None:
            self.bound_escape.reset()

    def _challenger(self) -> 'FrictionEstimator':
        """A fresh estimator of the current configuration, without trials of its own (a bound-escape challenger)."""
        return FrictionEstimator(self.config.replace(omega_s_escape_trial=0.0))

    def resume_after(self, other: 'FrictionEstimator') -> None:
        """Take the next sample as the one after ``other``'s last (predicted over the interval from its stamp), as a
        challenger started beside ``other`` does."""
        self._last_stamp = other._last_stamp

    def _adopt(self, winner: 'FrictionEstimator') -> None:
        """Continue from ``winner``'s filter and parameter bookkeeping (a won bound-escape trial); the input rules'
        NIS gate stays the one set on this estimator."""
        gate = self.filter.nis_gate
        self.filter = winner.filter
        self.filter.nis_gate = gate
        self.omega_s_memory = winner.omega_s_memory
        self.alpha_noise_adaptation = winner.alpha_noise_adaptation

    def _reset_memory(self) -> None:
        if self.omega_s_memory is not None:
            self.omega_s_memory.reset(np.diag(self.filter.cov)[self.omega_s_memory.indices])

    def retune(self, config: FrictionEstimatorConfig) -> None:
        """New noise levels at runtime, keeping the filter's whole state (mean, covariance, window,
        counters, last stamp): only the Q of later transitions and the R of later updates change.

        ``config`` may differ from the current one only in :data:`NOISE_SETTINGS`; anything else needs a
        new estimator (``ValueError`` naming the settings, nothing changed).
        """
        if not isinstance(config, FrictionEstimatorConfig):
            raise ValueError(f'config must be a FrictionEstimatorConfig, got {type(config).__name__}')
        old = self.config
        fixed = [f.name for f in dataclasses.fields(config)
                 if f.name not in NOISE_SETTINGS and getattr(config, f.name) != getattr(old, f.name)]
        if fixed:
            raise ValueError(f'retune changes noise settings only ({", ".join(NOISE_SETTINGS)}); '
                             f'these need a new estimator: {", ".join(fixed)}')
        noise_model = MotorProcessModel(J=config.J, omega_s=config.omega_s, dt=config.dt,
                                        max_substep=config.max_substep, layout=config.layout,
                                        **_noise_kwargs(config))
        Q_nominal = noise_model.process_noise(config.dt)
        R = np.array([[config.R]])
        self.filter.set_noise(Q=Q_nominal, R=R)
        if self.bound_escape is not None:     # a challenger of the old noise settings would be judged unfairly
            self.bound_escape.reset()
        self.config = config
        self._noise_model, self._Q_nominal, self._R = noise_model, Q_nominal, R
        self._last_dt = None
        self._last_Q = None

    @property
    def last_stamp(self) -> float | None:
        """The stamp (s) of the last sample the filter took, or None before the first."""
        return self._last_stamp

    def omega_s_estimate(self) -> tuple[float, float]:
        """``(omega_s, std)`` of the current estimate (rad/s): ``exp`` of the log omega_s mean (its median) and
        the first-order std ``omega_s * std(log omega_s)``; ``(config.omega_s, 0.0)`` when omega_s is fixed."""
        return _omega_s_of(self.filter.mean, self.filter.cov, self.config)

    def _process_noise(self, dt: float) -> np.ndarray | None:
        """Q for an interval of ``dt``; ``None`` (the filter's own, already validated, nominal Q) when
        ``dt`` is the nominal step up to stamp round-off -- that skips a per-step matrix check."""
        if abs(dt - self.config.dt) <= 1e-9 * self.config.dt:
            return None
        last = self._last_dt
        # A stream at another constant rate computes (and the filter checks) Q once: intervals equal up to stamp
        # round-off share it, as they share an fx call (batch_motor_inputs).
        if last is None or abs(dt - last) > 1e-9 * last:
            self._last_dt = dt
            Q = self._noise_model.process_noise(dt)
            Q.flags.writeable = False   # immutable: the filter checks it once and then trusts it (_process_cov)
            self._last_Q = Q
        return self._last_Q

    def step(self, stamp: float, angle: float, torque: float) -> FrictionEstimate:
        """Predict from the previous stamp to ``stamp`` under ``torque`` and update with ``angle``.

        Args:
            stamp: sample time (s). The first sample is predicted over the nominal ``dt`` from the
                initial estimate; later ones over ``stamp - previous stamp``.
            angle: encoder angle (rad).
            torque: torque applied since the previous sample (N m, zero-order hold).
        Raises:
            ValueError: non-finite input, or ``stamp`` not after the previous one (nothing is changed).
        """
        mean, cov = self._advance(stamp, angle, torque)
        return self._package(self._last_stamp, mean, cov)

    def step_values(self, stamp: float, angle: float, torque: float) -> EstimateRow:
        """:meth:`step` for offline use: the same numbers, as an :class:`EstimateRow` (a tuple of 12 floats in
        ``ESTIMATE_COLUMNS`` order), without building a :class:`FrictionEstimate` (nor ``nis`` /
        ``repair_count``, which the filter keeps). Raises like :meth:`step`."""
        mean, cov = self._advance(stamp, angle, torque)
        if self._compiled_row is not None:     # the same numbers, computed in one compiled call
            return EstimateRow._make(
                self._compiled_row(mean, cov, self.config.omega_s, self.config.estimate_omega_s).tolist())
        std = np.sqrt(np.maximum(np.diag(cov), 0.0)).tolist()
        theta, omega, a0, a1, a2 = mean[:5].tolist()
        omega_s = _omega_s_of(mean, cov, self.config)[0] if self.config.estimate_omega_s else self.config.omega_s
        return EstimateRow(theta, omega, stribeck_torque(omega, a0, a1, a2, omega_s), std[0], std[1],
                           friction_torque_std(mean, cov, omega_s), a0, a1, a2, std[2], std[3], std[4])

    def run(self, stamps, angles, torques, out: np.ndarray | None = None) -> np.ndarray:
        """:meth:`step_values` over many samples: stamps, angles, torques (T,) -> rows (T, 12) in
        ``ESTIMATE_COLUMNS`` order (into ``out`` if given), the same numbers as a :meth:`step` loop.

        Raises:
            ValueError: inputs not of one length T (nothing is changed), or a row :meth:`step` would
                reject: the message names the row; rows before it are in ``out`` and the estimator is
                in the state after them, as after a :meth:`step` loop that stopped there.
        """
        columns = [np.asarray(v, dtype=float) for v in (stamps, angles, torques)]
        if any(c.ndim != 1 for c in columns) or len({len(c) for c in columns}) != 1:
            raise ValueError(f'stamps, angles, torques must be 1-D of one length, got shapes '
                             f'{[c.shape for c in columns]}')
        count = len(columns[0])
        if out is None:
            out = np.empty((count, len(ESTIMATE_COLUMNS)))
        elif out.shape != (count, len(ESTIMATE_COLUMNS)):
            raise ValueError(f'out must have shape {(count, len(ESTIMATE_COLUMNS))}, got {out.shape}')
        step_values = self.step_values
        for k, (stamp, angle, torque) in enumerate(zip(*(c.tolist() for c in columns))):
            try:
                out[k] = step_values(stamp, angle, torque)
            except ValueError as exc:
                raise ValueError(f'row {k}: {exc}') from None
        return out

    def _advance(self, stamp, angle, torque):
        """Validate, predict and update; the filter's estimate (mean (n,), cov (n, n))."""
        stamp, angle, torque = _finite('stamp', stamp), _finite('angle', angle), _finite('torque', torque)
        if self._last_stamp is None:
            dt = self.config.dt
        else:
            dt = stamp - self._last_stamp
            if not dt > 0.0:
                raise ValueError(f'stamp {stamp!r} is not after the previous stamp {self._last_stamp!r}')
        Q = self._process_noise(dt)
        adaptation = self.alpha_noise_adaptation
        if adaptation is not None:
            if self.steps:      # the innovation of the previous step says whether the parameters lag
                adaptation.update(float(self.filter.last_nis), dt)
            scaled = adaptation.apply(self._Q_nominal if Q is None else Q)
            Q = None if scaled is self._Q_nominal else scaled
        memory = self.omega_s_memory
        if memory is not None:
            start = None
            if self.config.estimator == 'ukf':      # its time update clips the sigma points onto the bounds
                bounds = self.filter.bounds
                start = clipped_variances(self.filter.mean, self.filter.cov, self.filter._points, bounds.lower,
                                          bounds.upper, memory.indices)
            raised = memory.process_noise(self._Q_nominal if Q is None else Q, start)
            Q = Q if raised is self._Q_nominal else raised
            moved = memory.shift(self.filter.mean, self.filter.cov)
            if moved is not None:      # the forgotten information's mean: the filter restarts from the moved mean
                self.filter.reset(x0=moved, P0=np.array(self.filter.cov))
        if self._compiled_row is not None:
            self.filter.step_motor(angle, torque, dt, Q)
            mean, cov = self.filter._state      # (the writable arrays behind the filter's read-only views)
        else:
            est = self.filter.step(np.array([angle]), u=(torque, dt), Q=Q)
            mean, cov = est.mean, est.cov
        if memory is not None:
            memory.record(stamp, cov)
        self._last_stamp = stamp
        self.steps += 1
        if self.bound_escape is not None:
            winner = self.bound_escape.after_step(stamp, angle, torque, self)
            if winner is not None:
                self._adopt(winner)
                mean, cov = self.filter._state if self._compiled_row is not None else (self.filter.mean,
                                                                                      self.filter.cov)
        return mean, cov

    def _package(self, stamp, mean, cov) -> FrictionEstimate:
        omega_s, omega_s_std = _omega_s_of(mean, cov, self.config)
        if self._compiled_row is not None:     # the numbers step_values gives, bit for bit
            row = self._compiled_row(mean, cov, self.config.omega_s, self.config.estimate_omega_s)
            theta, omega, point, theta_std, omega_std, friction_std = row[:6].tolist()
            return FrictionEstimate(
                stamp=float(stamp), theta=theta, omega=omega, friction_torque=point, alpha=row[6:9].copy(),
                theta_std=theta_std, omega_std=omega_std, friction_std=friction_std, alpha_std=row[9:12].copy(),
                nis=float(self.filter.last_nis), repair_count=int(self.filter.repair_count), omega_s=omega_s,
                omega_s_std=omega_s_std)
        std = np.sqrt(np.maximum(np.diag(cov), 0.0))
        omega, alpha = float(mean[1]), mean[2:5]
        point = stribeck_torque(omega, float(alpha[0]), float(alpha[1]), float(alpha[2]), omega_s)
        return FrictionEstimate(
            stamp=float(stamp), theta=float(mean[0]), omega=omega, friction_torque=point,
            alpha=np.array(alpha, dtype=float), theta_std=float(std[0]), omega_std=float(std[1]),
            friction_std=friction_torque_std(mean, cov, omega_s), alpha_std=std[2:5].copy(),
            nis=float(self.filter.last_nis), repair_count=int(self.filter.repair_count), omega_s=omega_s,
            omega_s_std=omega_s_std)


def friction_torque_std(mean: np.ndarray, cov: np.ndarray, omega_s: float) -> float:
    """Std of ``F_f(omega; alpha)`` under ``N(mean, cov)`` of ``[theta, omega, alpha0..2]`` (5,), (5, 5) (a 6th
    state, log omega_s, is ignored: ``omega_s`` is taken as given).

    Away from ``omega = 0``: first order, ``g^T P g`` with ``g = dF/d[omega, alpha]``. Near zero the
    dominant term is the chance ``p = Phi(-|omega| / sigma_omega)`` that the sign is wrong, a jump of
    ``2 (alpha0 + alpha1)``: its variance ``p (1 - p) (2 (alpha0 + alpha1))^2`` is added. Closed form
    because it runs at every sample (a sigma-point set here costs more than the rest of the packaging).
    Never raises: an estimate whose std is beyond float range gets ``inf``.
    """
    omega, a0, a1, a2 = (float(v) for v in mean[1:5])
    var_omega = max(float(cov[1, 1]), 0.0)
    sign = 1.0 if omega > 0 else (-1.0 if omega < 0 else 0.0)
    # (Products, not ``** 2``: a float power raises OverflowError where a product overflows to inf.)
    r = omega / omega_s
    bump = math.exp(-(r * r))
    grad = np.array([sign * a1 * bump * (-2.0 * omega / (omega_s * omega_s)) + a2, sign, sign * bump, omega])
    var = float(grad @ cov[1:5, 1:5] @ grad)
    if var_omega > 0.0:
        p_wrong = 0.5 * math.erfc(abs(omega) / math.sqrt(2.0 * var_omega))
        if p_wrong > 0.0:                  # (0 x an overflowed jump would be NaN)
            jump = 2.0 * (a0 + a1)
            var += p_wrong * (1.0 - p_wrong) * (jump * jump)
    if math.isnan(var):                    # inf - inf of an estimate beyond float range: its std is too
        return math.inf
    return math.sqrt(max(var, 0.0))


def batch_motor_inputs(us, m: int):
    """One process-model input for K sigma sets of m columns each, set i under ``us[i] = (torque, dt)``:
    ``(torques repeated per column (K m,), dt)``, or None when the intervals differ (the model takes one dt
    per call). Intervals equal up to stamp round-off (1e-9 relative) count as equal and the newest is used:
    the substeps then differ by ~1e-16 relative, far below anything the filter resolves."""
    dt = us[-1][1]
    if any(abs(u[1] - dt) > 1e-9 * dt for u in us):
        return None
    return np.repeat(np.array([u[0] for u in us], dtype=float), m), dt


def state_bounds(config: FrictionEstimatorConfig) -> Bounds | None:
    """The filter's bounds for ``config``: alpha0..2 >= 0 with ``constrain_alpha`` or ``estimate_omega_s``, and
    log omega_s within ``[log omega_s_min, log omega_s_max]`` with ``estimate_omega_s``; None with neither."""
    if not config.alphas_constrained:         # (estimate_omega_s constrains the alphas too)
        return None
    lower, upper = {2: 0.0, 3: 0.0, 4: 0.0}, {}
    if config.estimate_omega_s:
        lower[5] = math.log(config.omega_s_min)
        upper[5] = math.log(config.omega_s_max)
    return Bounds.on(6 if config.estimate_omega_s else 5, lower=lower, upper=upper)


def _with_log_omega_s(x0: np.ndarray, P0: np.ndarray, config: FrictionEstimatorConfig):
    """x0 (5,), P0 (5, 5) -> (6,), (6, 6) with the initial log omega_s and its prior variance appended."""
    P = np.zeros((6, 6))
    P[:5, :5] = P0
    P[5, 5] = config.log_omega_s_std ** 2
    return np.append(x0, math.log(config.omega_s)), P


def _omega_s_of(mean: np.ndarray, cov: np.ndarray, config: FrictionEstimatorConfig) -> tuple[float, float]:
    """(omega_s, first-order std) of an estimate (see :meth:`FrictionEstimator.omega_s_estimate`)."""
    if not config.estimate_omega_s:
        return config.omega_s, 0.0
    value = math.exp(min(max(float(mean[5]), -LOG_OMEGA_S_LIMIT), LOG_OMEGA_S_LIMIT))   # as F reads it
    return value, value * math.sqrt(max(float(cov[5, 5]), 0.0))


def _finite(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number, got {value!r}') from None
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return value


def _noise_kwargs(config: FrictionEstimatorConfig) -> dict:
    """Spectral densities in the process model's keyword names."""
    return dict(q_theta=config.angle_noise_density, q_omega=config.velocity_noise_density,
                q_alpha=config.alpha_noise_density, q_log_omega_s=config.log_omega_s_noise_density)
