"""Noise densities fitted to data: maximum likelihood of the filter's innovations.

For a stream of encoder samples and the torques applied between them, each estimator setting gives the filter's
one-step predictions; with innovation ``e_k`` (the angle minus its prediction from the samples before) and its
predicted variance ``S_k``, the log-likelihood of the stream is

    l(p) = sum_k -0.5 (log(2 pi S_k) + e_k^2 / S_k)

(exact for a linear-Gaussian model, the usual approximation otherwise). :func:`fit_noise` maximises it over
the logarithms of the chosen settings (:data:`PARAMETERS`: by default the velocity noise density, a common
factor on the alpha noise densities and the measurement variance; optionally J and omega_s, from a start near
enough for the filter to follow the data: J 50 % too large already makes it diverge) with
``scipy.optimize``, and gives each a 95 % interval from the Hessian of ``l`` in the log-parameters
(``exp(log p +- 1.96 sigma)``, sigma from the inverse of the negative Hessian: the asymptotic interval of a
maximum-likelihood fit). The consistency of the fit shows in the normalised innovations squared
``NIS_k = e_k^2 / S_k``: mean 1 and 5 % of samples outside the chi-square(1) 95 % band when the noise model is
right (:class:`NisConsistency`, before and after).

The measurement is the scalar angle, so ``S_k = e_k^2 / NIS_k`` from the filter's ``last_innovation`` and
``last_nis`` (both are computed from the same ``S_k``; a sample with ``e_k = 0`` exactly, which has
probability zero with a continuous prediction, is left out and counted). The UKF is the filter to fit with:
it is the cheapest, and its innovations are those of one recursion; the fitted densities apply to every filter.
The fit runs the filter with a fixed Q (``alpha_noise_adaptation`` off): the densities it finds are the base the
adaptation scales, and the configuration it returns keeps the adaptation setting it was given.
"""
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rukf_ros.dynamics.motor_constants import MOTOR

from .friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from .nis_monitor import innovation_log_likelihood

#: Settings the fit can adjust, each through its logarithm. ``alpha_noise_scale`` multiplies the three alpha
#: noise densities of the starting configuration.
PARAMETERS = ('velocity_noise_density', 'alpha_noise_scale', 'measurement_variance', 'J', 'omega_s')
DEFAULT_PARAMETERS = ('velocity_noise_density', 'alpha_noise_scale', 'measurement_variance')
UNITS = {'velocity_noise_density': '(rad/s)^2/s', 'alpha_noise_scale': 'x the starting alpha densities',
         'measurement_variance': 'rad^2', 'J': 'kg m^2', 'omega_s': 'rad/s'}
#: Two-sided 95 % band of chi-square with one degree of freedom (scipy.stats.chi2.ppf(0.025 / 0.975, 1)).
NIS_BAND = (0.000982069117175, 5.02388618731)
Z95 = 1.959963984540054
#: The search stays within this factor of the starting value (in each direction) of every parameter.
SEARCH_RANGE = 1e4
#: A mean NIS above this: the filter does not follow the data (it has diverged from them) at those settings.
LOST_NIS = 10.0
#: Step of the finite-difference Hessian, in log-parameter (about 5 % of the value).
HESSIAN_STEP = 0.05


@dataclass(frozen=True)
class SampleStream:
    """What an estimator is fed: stamps (s), encoder angles (rad) and the torque applied since the previous
    sample (N m), (T,) each; ``segments`` the indices where the estimator restarts (always starting with 0),
    as the node's input rules restart it after a time jump or a long gap."""
    stamps: np.ndarray
    angles: np.ndarray
    torques: np.ndarray
    segments: tuple[int, ...] = (0,)

    def __post_init__(self):
        arrays = [np.asarray(getattr(self, name), dtype=float) for name in ('stamps', 'angles', 'torques')]
        if any(a.ndim != 1 for a in arrays) or len({a.size for a in arrays}) != 1:
            raise ValueError(f'stamps, angles and torques must be 1-D of one length, got {[a.shape for a in arrays]}')
        for name, a in zip(('stamps', 'angles', 'torques'), arrays):
            if not np.all(np.isfinite(a)):
                raise ValueError(f'{name} must be finite')
            object.__setattr__(self, name, a)
        segments = tuple(int(s) for s in self.segments)
        if not segments or segments[0] != 0 or any(b <= a for a, b in zip(segments, segments[1:])) \
                or segments[-1] >= max(len(arrays[0]), 1):
            raise ValueError(f'segments must start at 0 and increase within the stream, got {self.segments!r}')
        object.__setattr__(self, 'segments', segments)

    def __len__(self):
        return len(self.stamps)


@dataclass(frozen=True)
class NisConsistency:
    """Mean NIS and the fraction of samples outside the chi-square(1) 95 % band (5 % when consistent)."""
    mean: float
    outside: float
    samples: int

    @classmethod
    def of(cls, nis: np.ndarray) -> 'NisConsistency':
        """The consistency of the NIS values ``nis`` (any shape; NaN figures when empty)."""
        nis = np.asarray(nis, dtype=float)
        outside = float(np.mean((nis < NIS_BAND[0]) | (nis > NIS_BAND[1]))) if nis.size else math.nan
        return cls(float(np.mean(nis)) if nis.size else math.nan, outside, int(nis.size))

    def text(self) -> str:
        """One line for users."""
        return f'mean NIS {self.mean:.3f} (consistent: 1), {100 * self.outside:.1f} % outside the 95 % band (5 %)'


@dataclass(frozen=True)
class Evaluation:
    """One pass of the filter over a stream: the log-likelihood, its samples and their NIS."""
    log_likelihood: float
    nis: np.ndarray
    used: int
    left_out: int


@dataclass
class NoiseFit:
    """Result of :func:`fit_noise`: the fitted settings, their 95 % intervals, the likelihood and the NIS
    consistency before (the starting configuration) and after."""
    names: tuple[str, ...]
    start: dict[str, float]
    values: dict[str, float]
    intervals: dict[str, tuple[float, float]]
    log_likelihood_start: float
    log_likelihood: float
    nis_start: NisConsistency
    nis: NisConsistency
    config: FrictionEstimatorConfig
    evaluations: int
    seconds: float
    converged: bool
    message: str
    samples: int
    skipped: int
    notes: list[str] = field(default_factory=list)

    def text(self) -> str:
        """The fit as a table for users (one parameter a line, with its unit)."""
        lines = [f'fitted {", ".join(self.names)} on {self.samples} samples (the first {self.skipped} not counted) '
                 f'with the {self.config.estimator.upper()}: {self.evaluations} filter runs, {self.seconds:.1f} s'
                 + ('' if self.converged else f' (optimizer: {self.message})'),
                 '  parameter                 start         fitted        95 % interval']
        for name in self.names:
            low, high = self.intervals[name]
            lines.append(f'  {name:<24s}  {self.start[name]:<12.4g}  {self.values[name]:<12.4g}  '
                         f'[{low:.4g}, {high:.4g}] {UNITS[name]}')
        lines += [f'  log-likelihood: {self.log_likelihood_start:.2f} -> {self.log_likelihood:.2f}',
                  f'  before: {self.nis_start.text()}', f'  after:  {self.nis.text()}']
        lines += [f'  note: {note}' for note in self.notes]
        return '\n'.join(lines)

    def parameters(self) -> dict:
        """The fitted estimator settings, as the node's parameters (``measurement_variance`` etc.)."""
        return {name: value for name, value in settings_of(self.config, self.names).items()}


def parameter_values(config: FrictionEstimatorConfig, names: Sequence[str], base: FrictionEstimatorConfig) -> dict:
    """The fitted quantities of ``config`` (``alpha_noise_scale`` relative to ``base``)."""
    out = {}
    for name in names:
        if name == 'alpha_noise_scale':
            ratios = [a / b for a, b in zip(config.alpha_noise_density, base.alpha_noise_density) if b > 0]
            out[name] = float(ratios[0]) if ratios else 1.0
        elif name == 'measurement_variance':
            out[name] = float(config.R)
        else:
            out[name] = float(getattr(config, name))
    return out


def with_parameters(base: FrictionEstimatorConfig, values: dict[str, float]) -> FrictionEstimatorConfig:
    """``base`` with the fitted quantities set (``alpha_noise_scale`` scales base's alpha densities)."""
    changes: dict[str, Any] = {}
    for name, value in values.items():
        if name == 'alpha_noise_scale':
            changes['alpha_noise_density'] = tuple(value * q for q in base.alpha_noise_density)
        elif name not in PARAMETERS:
            raise ValueError(f'unknown fit parameter {name!r} (known: {", ".join(PARAMETERS)})')
        else:
            changes[name] = float(value)
    return base.replace(**changes)


def settings_of(config: FrictionEstimatorConfig, names: Sequence[str]) -> dict:
    """The estimator settings a fit of ``names`` changes, with their values in ``config`` (plain floats/lists)."""
    fields = []
    for name in names:
        fields.append('alpha_noise_density' if name == 'alpha_noise_scale' else name)
    out = {}
    for name in fields:
        value = config.R if name == 'measurement_variance' else getattr(config, name)
        out[name] = [float(v) for v in value] if isinstance(value, tuple) else float(value)
    return out


def evaluate(config: FrictionEstimatorConfig, stream: SampleStream, skip: int = 0) -> Evaluation:
    """Run ``config``'s filter over ``stream``; the innovations' log-likelihood over samples ``skip`` onwards
    (the start-up, where the initial estimate is still being corrected, can be left out)."""
    estimator = FrictionEstimator(config)
    filt = estimator.filter
    step = estimator.step_values
    starts = set(stream.segments)
    count = len(stream)
    innovation = np.empty(count)
    nis = np.empty(count)
    for k, (stamp, angle, torque) in enumerate(zip(stream.stamps.tolist(), stream.angles.tolist(),
                                                   stream.torques.tolist())):
        if k in starts and k:
            estimator.reset()
        try:
            step(stamp, angle, torque)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError):
            # Settings so far off that the filter breaks down: the least likely of all.
            return Evaluation(-math.inf, np.full(0, math.nan), 0, count)
        innovation[k] = filt.last_innovation[0]
        nis[k] = filt.last_nis
    e, n = innovation[skip:], nis[skip:]
    usable = np.isfinite(n) & (n > 0) & np.isfinite(e)
    log_likelihood = float(np.sum(innovation_log_likelihood(e[usable], n[usable])))
    return Evaluation(log_likelihood, n[usable], int(usable.sum()), int(usable.size - usable.sum()))


def fit_noise(stream: SampleStream, base: FrictionEstimatorConfig | None = None,
              names: Sequence[str] = DEFAULT_PARAMETERS, skip: int = 0,
              progress: Callable[[int, float], None] | None = None, max_evaluations: int = 400) -> NoiseFit:
    """Maximise the innovations' log-likelihood of ``stream`` over the log of ``names`` (see the module
    docstring), starting from ``base`` (default: the UKF with the default settings). ``progress(evaluations,
    log_likelihood)`` is called after each filter run. Raises ``ValueError`` for a stream too short or
    unknown parameter names."""
    import scipy.optimize

    base = base if base is not None else FrictionEstimatorConfig(estimator='ukf')
    names = tuple(dict.fromkeys(names))
    unknown = [n for n in names if n not in PARAMETERS]
    if not names or unknown:
        raise ValueError(f'fit parameters must be a non-empty subset of {", ".join(PARAMETERS)}, got {list(names)}')
    if 'alpha_noise_scale' in names and not any(q > 0 for q in base.alpha_noise_density):
        raise ValueError('alpha_noise_scale cannot be fitted: the starting alpha noise densities are all 0')
    if 'velocity_noise_density' in names and base.velocity_noise_density <= 0:
        raise ValueError('velocity_noise_density cannot be fitted from a start of 0')
    if len(stream) - skip < 10 * (len(names) + 1):
        raise ValueError(f'{len(stream)} samples (after skipping {skip}) are too few to fit {len(names)} parameters')
    start = parameter_values(base, names, base)
    x0 = np.log([start[n] for n in names])
    started = time.perf_counter()
    calls = [0]
    cache: dict[bytes, Evaluation] = {}

    def run(x) -> Evaluation:
        key = np.asarray(x, dtype=float).tobytes()
        if key not in cache:
            values = dict(zip(names, np.exp(x).tolist()))
            try:
                # The likelihood is that of a fixed Q: the alpha noise adaptation, which moves Q with the very
                # innovations being fitted, is off in the fit (the densities fitted are what it scales).
                config = with_parameters(base, values).replace(alpha_noise_adaptation=0.0)
            except ValueError:                      # outside what the settings accept
                cache[key] = Evaluation(-math.inf, np.full(0, math.nan), 0, 0)
            else:
                cache[key] = evaluate(config, stream, skip)
            calls[0] += 1
            if progress is not None:
                progress(calls[0], cache[key].log_likelihood)
        return cache[key]

    def objective(x) -> float:
        value = run(x).log_likelihood
        return -value if math.isfinite(value) else 1e300

    first = run(x0)
    if not math.isfinite(first.log_likelihood):
        raise ValueError('the starting settings do not run over this stream (the filter breaks down)')
    bounds = [(x - math.log(SEARCH_RANGE), x + math.log(SEARCH_RANGE)) for x in x0]
    # Nelder-Mead: derivative-free (the likelihood of a quantised stream is not smooth at the finest scale);
    # xatol 1e-2 in log-parameter is 1 % of each value, well inside the intervals.
    result = scipy.optimize.minimize(objective, x0, method='Nelder-Mead', bounds=bounds,
                                     options=dict(xatol=1e-2, fatol=0.05, maxfev=max_evaluations,
                                                  initial_simplex=_simplex(x0)))
    x = np.asarray(result.x, dtype=float)
    best = run(x)
    notes: list[str] = []
    sigma = _log_std(lambda z: run(z).log_likelihood, x, notes)
    at_bound = [n for n, xi, (lo, hi) in zip(names, x, bounds) if min(xi - lo, hi - xi) < 1e-2]
    if at_bound:
        notes.append(f'{", ".join(at_bound)} at the edge of the search range (x{SEARCH_RANGE:g} of the start): '
                     'the data do not bound it there')
    before, after = NisConsistency.of(first.nis), NisConsistency.of(best.nis)
    if before.mean > LOST_NIS:
        notes.append(f'the filter does not follow the data with the starting settings (mean NIS {before.mean:.3g}): '
                     'the search may have been lost on that plateau; start closer (J within about 30 %)')
    if after.mean > LOST_NIS:
        notes.append(f'the fitted settings do not describe the data either (mean NIS {after.mean:.3g})')
    values = dict(zip(names, np.exp(x).tolist()))
    intervals = {n: (float(np.exp(xi - Z95 * s)), float(np.exp(xi + Z95 * s))) for n, xi, s in zip(names, x, sigma)}
    return NoiseFit(names=names, start=start, values=values, intervals=intervals,
                    log_likelihood_start=first.log_likelihood, log_likelihood=best.log_likelihood,
                    nis_start=before, nis=after,
                    config=with_parameters(base, values), evaluations=calls[0],
                    seconds=time.perf_counter() - started, converged=bool(result.success),
                    message=str(result.message), samples=best.used, skipped=skip, notes=notes)


def _simplex(x0: np.ndarray) -> np.ndarray:
    """Initial Nelder-Mead simplex: each log-parameter moved by log(3) (the default 5 % is too timid for
    settings off by orders of magnitude)."""
    simplex = np.tile(x0, (len(x0) + 1, 1))
    for i in range(len(x0)):
        simplex[i + 1, i] += math.log(3.0)
    return simplex


def _log_std(log_likelihood: Callable[[np.ndarray], float], x: np.ndarray, notes: list[str]) -> np.ndarray:
    """Standard deviations of the log-parameters from the central-difference Hessian of ``log_likelihood``
    at ``x``: ``sqrt(diag((-H)^-1))``; inf where the likelihood is flat or not concave there (noted)."""
    n, h = len(x), HESSIAN_STEP
    f0 = log_likelihood(x)
    H = np.empty((n, n))
    for i in range(n):
        ei = np.eye(n)[i] * h
        H[i, i] = (log_likelihood(x + ei) - 2.0 * f0 + log_likelihood(x - ei)) / h ** 2
        for j in range(i):
            ej = np.eye(n)[j] * h
            H[i, j] = H[j, i] = (log_likelihood(x + ei + ej) - log_likelihood(x + ei - ej)
                                 - log_likelihood(x - ei + ej) + log_likelihood(x - ei - ej)) / (4.0 * h * h)
    information = -H
    try:
        eigenvalues = np.linalg.eigvalsh(information)
    except np.linalg.LinAlgError:
        eigenvalues = np.array([-1.0])
    if not np.all(np.isfinite(information)) or eigenvalues.min() <= 0:
        notes.append('the log-likelihood is not curved downwards in every direction at the fit: the intervals '
                     'of the flat directions are unbounded')
        diagonal = np.diag(information)
        return np.where(diagonal > 0, 1.0 / np.sqrt(np.maximum(diagonal, 1e-300)), math.inf)
    return np.sqrt(np.diag(np.linalg.inv(information)))


def simulate_stream(duration: float, velocity_noise_density: float, measurement_variance: float,
                    config: FrictionEstimatorConfig | None = None, alpha=MOTOR.alpha, seed: int = 0,
                    torque_amplitude: float = 0.8, torque_hz: float = 0.5) -> SampleStream:
    """A stream from the estimator's own process model with known noise: the motor (``config``'s J and
    omega_s, friction ``alpha``) driven by a sinusoidal torque through velocity reversals, white noise of
    density ``velocity_noise_density`` on d omega / dt (and the configured angle noise), the angle measured
    with Gaussian noise of variance ``measurement_variance``. What a fit on it must recover."""
    from rukf_ros.dynamics.process_model import MotorProcessModel
    config = config if config is not None else FrictionEstimatorConfig(estimator='ukf')
    dt = config.dt
    model = MotorProcessModel(J=config.J, omega_s=config.omega_s, dt=dt, max_substep=config.max_substep,
                              q_theta=config.angle_noise_density, q_omega=velocity_noise_density, q_alpha=0.0)
    steps = int(round(duration / dt))
    root = np.linalg.cholesky(model.process_noise(dt)[:2, :2])
    rng = np.random.default_rng(seed)
    t = np.arange(steps) * dt
    torques = torque_amplitude * np.sin(2.0 * math.pi * torque_hz * t)
    x = np.array([[0.0], [0.0], [alpha[0]], [alpha[1]], [alpha[2]]])
    angles = np.empty(steps)
    applied = np.zeros(steps)
    for k in range(steps):
        if k:
            x = model(x, (float(torques[k - 1]), dt))
            x[:2, 0] += root @ rng.standard_normal(2)
            applied[k] = torques[k - 1]
        angles[k] = x[0, 0] + math.sqrt(measurement_variance) * rng.standard_normal()
    return SampleStream(t, angles, applied)
