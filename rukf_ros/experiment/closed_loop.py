"""The paper's Section 4 experiment, offline: plant, encoder, estimator and controller in one loop.

Per 1 ms sample ``k`` (time ``t_k = k dt``)::

    y_k   = encoder(theta(t_k))                         quantised angle
    x_hat = estimator.step(t_k, y_k, u_{k-1})           UKF / RUKF / IRUKF, fed the torque applied since t_{k-1}
    u_k   = controller(reference(t_k), x_hat)           PD + F_f(omega_hat; alpha_hat), saturated
    plant.advance(u_k + d_k, dt)                        Filippov integration on a finer internal step

What the seed controls: the plant's torque disturbance ``d_k`` (white, zero-mean Gaussian, held over each
sample, std ``disturbance_std``) and the offset of the encoder's count grid (uniform in one count), so the
quantisation error sequence differs between seeds; each from its own generator (:func:`seed_streams`).
Everything else is deterministic: the same seed gives the identical trace, and a shorter run of a seed is
the start of a longer one.
"""
import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rukf_ros.control.law import ControllerGains, FrictionCompensatingPD
from rukf_ros.control.reference import PaperReference
from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.dynamics.motor_constants import MOTOR
from rukf_ros.experiment.traces import COLUMNS, Trace
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig

PROGRESS_EVERY = 1000   # samples between progress callbacks


@dataclass(frozen=True)
class ClosedLoopConfig:
    """One closed-loop run. Plant numbers are the project's own (the paper's reference [16] is unavailable)."""

    duration: float = 400.0                      # s
    dt: float = 1e-3                             # sample time (s)
    plant_substep: float = 1e-4                  # plant integration step (s)
    J: float = MOTOR.J                           # kg m^2
    true_alpha: tuple[float, float, float] = MOTOR.alpha
    true_omega_s: float = MOTOR.omega_s          # rad/s
    counts_per_rev: int = MOTOR.counts_per_rev
    disturbance_std: float = 0.005               # N m, per-sample white torque disturbance
    seed: int = 0
    estimator: FrictionEstimatorConfig = field(default_factory=FrictionEstimatorConfig)
    gains: ControllerGains = field(default_factory=ControllerGains)
    reference: PaperReference = field(default_factory=PaperReference)

    def __post_init__(self):
        for name in ('duration', 'dt', 'plant_substep', 'J', 'true_omega_s'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a finite number > 0, got {value!r}')
        if self.plant_substep > self.dt:
            raise ValueError(f'plant_substep ({self.plant_substep}) must not exceed dt ({self.dt})')
        if not (np.isfinite(self.disturbance_std) and self.disturbance_std >= 0):
            raise ValueError(f'disturbance_std must be finite and >= 0, got {self.disturbance_std!r}')
        alpha = np.asarray(self.true_alpha, dtype=float)
        if alpha.shape != (3,) or not np.all(np.isfinite(alpha)) or np.any(alpha < 0):
            raise ValueError(f'true_alpha must be 3 finite numbers >= 0, got {self.true_alpha!r}')
        object.__setattr__(self, 'true_alpha', tuple(float(a) for a in alpha))
        if not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f'seed must be an integer >= 0, got {self.seed!r}')
        if not isinstance(self.estimator, FrictionEstimatorConfig):
            raise ValueError('estimator must be a FrictionEstimatorConfig')
        if not isinstance(self.gains, ControllerGains):
            raise ValueError('gains must be a ControllerGains')
        if abs(self.estimator.dt - self.dt) > 1e-15:
            object.__setattr__(self, 'estimator', self.estimator.replace(dt=self.dt))

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))

    def replace(self, **changes) -> 'ClosedLoopConfig':
        return dataclasses.replace(self, **changes)

    def to_mapping(self) -> dict:
        return dataclasses.asdict(self)


def run_closed_loop(config: ClosedLoopConfig,
                    progress: Callable[[int], None] | None = None) -> Trace:
    """Simulate ``config.duration`` seconds; returns the full-rate :class:`Trace`.

    ``progress(n)`` is called with the number of samples done since the previous call (every
    :data:`PROGRESS_EVERY` samples and at the end), e.g. ``tqdm.update``.
    """
    steps = config.steps
    disturbance_rng, encoder_rng = seed_streams(config.seed)
    disturbance = (disturbance_rng.normal(0.0, config.disturbance_std, steps) if config.disturbance_std > 0
                   else np.zeros(steps))
    encoder = Encoder(counts_per_rev=config.counts_per_rev)
    grid_offset = float(encoder_rng.uniform(0.0, encoder.resolution))

    plant = MotorPlant(MotorParameters(J=config.J, alpha=config.true_alpha, omega_s=config.true_omega_s),
                       substep=config.plant_substep)
    plant.reset(theta=0.0, omega=0.0)
    estimator = FrictionEstimator(config.estimator)
    law = FrictionCompensatingPD(config.gains, J=config.estimator.J, omega_s=config.estimator.omega_s)

    t = np.arange(steps) * config.dt
    ref = config.reference.evaluate(t)
    out = {name: np.empty(steps) for name in COLUMNS}
    out['t'][:] = t
    out['theta_ref'][:] = ref.theta
    out['omega_ref'][:] = ref.omega
    theta_ref, omega_ref, alpha_ref = ref.theta.tolist(), ref.omega.tolist(), ref.alpha.tolist()
    cols = [out[name] for name in ('theta', 'omega', 'angle_measured', 'theta_hat', 'omega_hat',
                                   'alpha0_hat', 'alpha1_hat', 'alpha2_hat', 'alpha0_std', 'alpha1_std',
                                   'alpha2_std', 'friction_true', 'friction_hat', 'friction_std', 'torque',
                                   'compensation', 'nis', 'omega_s_hat', 'omega_s_std')]
    (c_theta, c_omega, c_meas, c_th, c_wh, c_a0, c_a1, c_a2, c_s0, c_s1, c_s2, c_ft, c_fh, c_fs, c_u,
     c_comp, c_nis, c_ws, c_wss) = cols
    # With an estimated omega_s the compensation uses the current estimate (else the fixed setting).
    estimated = config.estimator.estimate_omega_s

    torque_prev = 0.0
    wall_start = time.perf_counter()
    for k in range(steps):
        theta, omega = plant.state
        friction_true = plant.friction_torque()
        angle = float(encoder.measure(theta + grid_offset)) - grid_offset
        est = estimator.step(t[k], angle, torque_prev)
        ctrl = law.torque(theta_ref[k], omega_ref[k], alpha_ref[k], est.theta, est.omega, est.alpha,
                          omega_s=est.omega_s if estimated else None)
        plant.advance(ctrl.torque + disturbance[k], config.dt)
        torque_prev = ctrl.torque

        c_theta[k], c_omega[k], c_meas[k] = theta, omega, angle
        c_th[k], c_wh[k] = est.theta, est.omega
        c_a0[k], c_a1[k], c_a2[k] = est.alpha
        c_s0[k], c_s1[k], c_s2[k] = est.alpha_std
        c_ft[k], c_fh[k], c_fs[k] = friction_true, est.friction_torque, est.friction_std
        c_u[k], c_comp[k], c_nis[k] = ctrl.torque, ctrl.compensation, est.nis
        c_ws[k], c_wss[k] = est.omega_s, est.omega_s_std
        if progress is not None and (k + 1) % PROGRESS_EVERY == 0:
            progress(PROGRESS_EVERY)
    wall = time.perf_counter() - wall_start
    if progress is not None and steps % PROGRESS_EVERY:
        progress(steps % PROGRESS_EVERY)

    meta = {
        'config': config.to_mapping(),
        'label': run_label(config),
        'wall_time': wall,
        'real_time_factor': config.duration / wall if wall > 0 else float('inf'),
        'repair_count': int(estimator.filter.repair_count),
        'encoder_grid_offset': grid_offset,
        'seed_controls': 'torque disturbance sequence and encoder grid offset',
        'columns': COLUMNS,
    }
    return Trace(out, meta)


def seed_streams(seed: int):
    """One generator per purpose (disturbance, encoder grid), spawned from ``seed``: what one purpose draws
    (the disturbance array's length is the run's) cannot shift another's numbers, so a seed gives the same
    trace at every duration (a shorter run is the start of a longer one)."""
    return tuple(np.random.default_rng(child) for child in np.random.SeedSequence(seed).spawn(2))


def run_label(config: ClosedLoopConfig) -> str:
    """File-name friendly label, e.g. ``rukf_h4_ws2.4_seed0``, ``irukf_h4_M2_ws0.01_qa10_seed3``,
    ``ukf_ws0.01_est_con_seed0`` (omega_s estimated, alpha constrained), ``irukf_h4_M2_ws2.4_ad10_seed0`` (alpha
    process noise adapted, time constant 10 s)."""
    est = config.estimator
    names = {'rukf': f'rukf_h{est.horizon}', 'irukf': f'irukf_h{est.horizon}_M{est.iterations}'}
    name = names.get(est.estimator, 'ukf')
    comp = '' if config.gains.compensation else '_nocomp'
    scale = alpha_noise_scale(est)
    noise = '' if scale == 1.0 else f'_qa{scale:g}'
    estimated = '_est' if est.estimate_omega_s else ''
    constrained = '_con' if est.constrain_alpha else ''
    adapted = f'_ad{est.alpha_noise_adaptation:g}' if est.alpha_noise_adaptation else ''
    return f'{name}_ws{est.omega_s:g}{estimated}{constrained}{noise}{adapted}{comp}_seed{config.seed}'


def alpha_noise_scale(estimator: FrictionEstimatorConfig) -> float:
    """The factor by which the alpha process noise differs from the default (1.0 when it does not, or when
    the three densities are not scaled alike), rounded to 6 significant digits."""
    default = FrictionEstimatorConfig().alpha_noise_density
    ratios = {float(f'{q / d:.6g}') for q, d in zip(estimator.alpha_noise_density, default) if d > 0}
    return ratios.pop() if len(ratios) == 1 else 1.0
