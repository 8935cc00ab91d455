"""FrictionEstimator: the assembly (dt from stamps, Q(dt) per step, R from the encoder), its input
checks, reset, config mapping, and the friction-torque spread against Monte Carlo."""
import math

import numpy as np
import pytest

from rukf_ros.control.law import stribeck_torque
from rukf_ros.dynamics.friction import friction_torque
from rukf_ros.dynamics.process_model import MotorProcessModel
from rukf_ros.estimation import RecedingHorizonUKF, UnscentedKalmanFilter
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig, friction_torque_std


def _samples(n=60, seed=0):
    """Irregular stamps, a plausible angle ramp and torques."""
    rng = np.random.default_rng(seed)
    stamps = np.cumsum(rng.uniform(0.5e-3, 2e-3, n)) + 3.0
    angles = 0.5 * np.sin(3.0 * stamps)
    torques = 0.8 * np.cos(3.0 * stamps)
    return stamps, angles, torques


def _hand_Q(dt, q_theta, q_omega, q_alpha):
    """Integrated white-noise covariance written out independently of the process model."""
    Q = np.zeros((5, 5))
    Q[0, 0] = q_theta * dt + q_omega * dt ** 3 / 3
    Q[0, 1] = Q[1, 0] = q_omega * dt ** 2 / 2
    Q[1, 1] = q_omega * dt
    Q[2:, 2:] = np.diag(np.asarray(q_alpha) * dt)
    return Q


@pytest.mark.parametrize('estimator,horizon', [('ukf', 1), ('rukf', 4)])
def test_assembly_matches_hand_built_filter(estimator, horizon):
    config = FrictionEstimatorConfig(estimator=estimator, horizon=horizon, counts_per_rev=2048,
                                     velocity_noise_density=3e-2, alpha_noise_density=(2e-4, 1e-4, 3e-6))
    est = FrictionEstimator(config)
    model = MotorProcessModel(J=0.01, omega_s=2.4, dt=1e-3, max_substep=1e-3)
    R = np.array([[(2 * math.pi / 2048) ** 2 / 12]])
    x0 = np.array([0.0, 0.0, 0.15, 0.1, 0.01])
    P0 = np.diag(np.square([0.01, 0.1, 0.3, 0.2, 0.02]))
    # The encoder reads the angle: H = [1 0 0 0 0] (test_estimation_linear_measurement proves H == hx).
    kwargs = dict(fx=model, measurement_matrix=np.array([[1.0, 0.0, 0.0, 0.0, 0.0]]),
                  Q=_hand_Q(1e-3, 1e-8, 3e-2, (2e-4, 1e-4, 3e-6)), R=R, x0=x0, P0=P0)
    ref = RecedingHorizonUKF(horizon=horizon, **kwargs) if estimator == 'rukf' else UnscentedKalmanFilter(**kwargs)
    stamps, angles, torques = _samples()
    previous = None
    for stamp, angle, torque in zip(stamps, angles, torques):
        dt = 1e-3 if previous is None else stamp - previous   # first sample: the nominal step
        previous = stamp
        expected = ref.step(np.array([angle]), u=(torque, dt), Q=_hand_Q(dt, 1e-8, 3e-2, (2e-4, 1e-4, 3e-6)))
        got = est.step(stamp, angle, torque)
        np.testing.assert_allclose([got.theta, got.omega, *got.alpha], expected.mean, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(got.alpha_std, np.sqrt(np.diag(expected.cov))[2:], rtol=1e-12)
        assert got.stamp == stamp
        assert got.nis == pytest.approx(ref.last_nis, rel=1e-12)
        assert got.friction_torque == pytest.approx(
            float(friction_torque(np.array([got.omega]), got.alpha, 2.4)[0]), rel=1e-12, abs=1e-15)


def test_ukf_equals_rukf_with_horizon_one():
    a = FrictionEstimator(FrictionEstimatorConfig(estimator='ukf'))
    b = FrictionEstimator(FrictionEstimatorConfig(estimator='rukf', horizon=1))
    for stamp, angle, torque in zip(*_samples(40)):
        ea, eb = a.step(stamp, angle, torque), b.step(stamp, angle, torque)
        np.testing.assert_allclose([ea.theta, ea.omega, *ea.alpha], [eb.theta, eb.omega, *eb.alpha],
                                   rtol=1e-9, atol=1e-12)


def test_long_gap_is_predicted_not_rejected():
    est = FrictionEstimator(FrictionEstimatorConfig())
    for k in range(20):
        regular = est.step(k * 1e-3, 0.0, 0.0)
    after_gap = est.step(19e-3 + 3.0, 0.0, 0.0)         # three seconds without samples
    values = [after_gap.theta, after_gap.omega, after_gap.friction_torque, after_gap.theta_std,
              after_gap.friction_std, *after_gap.alpha, *after_gap.alpha_std]
    assert np.all(np.isfinite(values))
    assert after_gap.alpha_std[0] > regular.alpha_std[0]    # 3 s of random-walk drift widen alpha
    assert after_gap.omega_std > regular.omega_std


@pytest.mark.parametrize('bad', [
    (float('nan'), 0.0, 0.0), (1.0, float('inf'), 0.0), (1.0, 0.0, float('nan')), (1.0, 'x', 0.0),
    (0.001, 0.0, 0.0),     # not after the previous stamp (duplicate)
    (0.0005, 0.0, 0.0),    # backwards
])
def test_bad_input_raises_and_leaves_state_alone(bad):
    est = FrictionEstimator(FrictionEstimatorConfig())
    twin = FrictionEstimator(FrictionEstimatorConfig())
    est.step(0.0, 0.0, 0.1)
    twin.step(0.0, 0.0, 0.1)
    est.step(0.001, 0.001, 0.1)
    twin.step(0.001, 0.001, 0.1)
    with pytest.raises(ValueError):
        est.step(*bad)
    a, b = est.step(0.002, 0.002, 0.1), twin.step(0.002, 0.002, 0.1)
    assert (a.theta, a.omega, *a.alpha) == (b.theta, b.omega, *b.alpha)


def test_reset_restarts_identically():
    est = FrictionEstimator(FrictionEstimatorConfig())
    samples = list(zip(*_samples(30)))
    first = [est.step(*s) for s in samples]
    est.reset()
    assert est.last_stamp is None
    second = [est.step(*s) for s in samples]
    for a, b in zip(first, second):
        assert (a.theta, a.omega, *a.alpha) == (b.theta, b.omega, *b.alpha)


def test_config_from_mapping():
    config = FrictionEstimatorConfig.from_mapping({'estimator': 'UKF', 'horizon': 2, 'initial_alpha': [0.1, 0.1, 0.0]})
    assert config.estimator == 'ukf' and config.initial_alpha == (0.1, 0.1, 0.0)
    assert FrictionEstimatorConfig.from_mapping(config.to_mapping()) == config
    with pytest.raises(ValueError, match='horizn'):
        FrictionEstimatorConfig.from_mapping({'horizn': 3})
    with pytest.raises(ValueError, match='horizon'):
        FrictionEstimatorConfig.from_mapping({'horizon': 0})
    with pytest.raises(ValueError, match='initial_std'):
        FrictionEstimatorConfig.from_mapping({'initial_std': [1.0, 1.0, 1.0]})
    with pytest.raises(ValueError, match='omega_s'):
        FrictionEstimatorConfig.from_mapping({'omega_s': -2.4})
    with pytest.raises(ValueError, match='estimator'):
        FrictionEstimatorConfig.from_mapping({'estimator': 'ekf'})
    with pytest.raises(ValueError, match='measurement_variance'):
        FrictionEstimatorConfig(measurement_variance=float('nan'))
    assert FrictionEstimatorConfig().R == pytest.approx((2 * math.pi / 4096) ** 2 / 12)


@pytest.mark.parametrize('omega,omega_std', [(3.0, 0.2), (0.05, 0.1), (0.0, 0.05)])
def test_friction_std_against_monte_carlo(omega, omega_std):
    rng = np.random.default_rng(1)
    mean = np.array([0.0, omega, 0.3, 0.2, 0.02])
    A = rng.normal(size=(5, 5)) * 0.2
    cov = np.diag([1e-4, omega_std ** 2, 0.02 ** 2, 0.015 ** 2, 0.002 ** 2]) + 1e-5 * (A @ A.T)
    cov[1, 1] = omega_std ** 2
    samples = rng.multivariate_normal(mean, cov, 200_000).T
    mc = np.std(friction_torque(samples[1], samples[2:5], 2.4))
    # The closed form is first order plus a sign-flip term: within 15 % of the sampled spread.
    assert friction_torque_std(mean, cov, 2.4) == pytest.approx(mc, rel=0.15)


@pytest.mark.parametrize('backend', ['reference', 'compiled'])
@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
def test_an_off_nominal_rate_checks_its_process_noise_once(monkeypatch, backend, estimator):
    """Per-step Q is held to the constructor's rule (a Cholesky test per step); the estimator's own Q(dt) is
    computed once per interval and handed over read-only, so a stream at another constant rate is checked once
    per rate, not per sample."""
    from rukf_ros.estimation import validation
    checked = []
    original = validation.step_covariance

    def counting(name, value, size):
        checked.append(name)
        return original(name, value, size)
    monkeypatch.setattr(validation, 'step_covariance', counting)
    est = FrictionEstimator(FrictionEstimatorConfig(estimator=estimator, backend=backend))
    dt = 1.5 * est.config.dt
    for k in range(50):
        est.step(k * dt, 0.001 * k, 0.1)
    later = 49 * dt
    for k in range(20):                                  # a second rate: one more check
        est.step(later + (k + 1) * 2 * dt, 0.05, 0.1)
    assert checked == ['Q', 'Q']


@pytest.mark.parametrize('omega, alpha', [(1e200, (1e200, 1e200, 1e200)), (-1e160, (1.0, 1e160, 0.0)),
                                          (1e-3, (1e200, 1e200, 0.0)), (1e155, (0.1, 0.1, 0.01))])
def test_the_published_numbers_of_a_huge_estimate_overflow_to_inf_not_to_an_exception(omega, alpha):
    """An estimate with huge (finite) velocity or friction parameters -- a filter run from a very wide prior
    gets there -- used to raise OverflowError (34, 'Numerical result out of range') from a float ** 2 in
    friction_torque_std. Its std is now inf (or a finite number), never NaN, never an exception; the compiled
    row gives the same."""
    mean = np.array([0.0, omega, *alpha])
    cov = np.eye(5)
    std = friction_torque_std(mean, cov, 2.4)
    assert std == math.inf or math.isfinite(std)
    point = stribeck_torque(omega, *alpha, 2.4)
    assert not math.isnan(point)
    from rukf_ros.motor_estimator import compiled
    if compiled.available():
        from rukf_ros.motor_estimator.compiled.kernels import published_row
        row = published_row(mean, cov, 2.4, False)
        assert row[5] == std and row[2] == point


@pytest.mark.parametrize('backend', ['reference', 'compiled'])
@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
def test_a_very_wide_prior_fails_only_with_value_errors(backend, estimator):
    """initial_std = 1e4 on every state: the filters lose precision (the UKF used to end in OverflowError, others
    in FloatingPointError 'covariance is not finite'). Whatever happens, a step returns numbers or raises a
    ValueError with the estimator unchanged -- nothing a caller catching ValueError does not expect."""
    est = FrictionEstimator(FrictionEstimatorConfig(estimator=estimator, backend=backend, initial_std=(1e4,) * 5))
    rng = np.random.default_rng(0)
    refused = 0
    for k in range(1500):
        t = k * est.config.dt
        before = np.array(est.filter.mean), est.steps
        try:
            row = est.step_values(t, 0.5 * math.sin(t) + 1e-4 * rng.standard_normal(), 0.3 * math.cos(t))
        except ValueError:
            refused += 1
            assert np.array_equal(est.filter.mean, before[0]) and est.steps == before[1]
            continue
        assert not any(math.isnan(v) for v in row[3:6] + row[9:12]), row   # stds: numbers or inf
    assert refused < 1500


@pytest.mark.parametrize('backend', ['reference', 'compiled'])
def test_an_interval_whose_process_noise_overflows_is_a_value_error(backend):
    """A stamp 1e300 s after the previous one: Q(dt) has dt ** 3, which raised OverflowError (34, 'Numerical
    result out of range'); now a ValueError naming dt, and the estimator goes on from where it was."""
    est = FrictionEstimator(FrictionEstimatorConfig(backend=backend))
    est.step(0.0, 0.0, 0.1)
    before = np.array(est.filter.mean), est.last_stamp
    with pytest.raises(ValueError, match=r'^dt 1e\+300 s is too long'):
        est.step(1e300, 0.0, 0.1)
    assert np.array_equal(est.filter.mean, before[0]) and est.last_stamp == before[1]
    est.step(est.config.dt, 0.0, 0.1)
