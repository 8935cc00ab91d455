"""FrictionEstimator with the iterated window UKF ('irukf'), and retune(): noise changes that keep the state."""
import math

import numpy as np
import pytest

from rukf_ros.dynamics.process_model import MotorProcessModel
from rukf_ros.estimation import IteratedWindowUKF, UnscentedKalmanFilter
from rukf_ros.motor_estimator.friction_estimator import (
    ESTIMATORS,
    FrictionEstimator,
    FrictionEstimatorConfig,
    batch_motor_inputs,
)


def samples(n=80, seed=0, regular=False):
    rng = np.random.default_rng(seed)
    steps = np.full(n, 1e-3) if regular else rng.uniform(0.5e-3, 2e-3, n)
    stamps = np.cumsum(steps) + 2.0
    return stamps, 0.4 * np.sin(4.0 * stamps), 0.9 * np.cos(4.0 * stamps)


def test_irukf_is_a_choice_with_validated_iterations():
    assert {'ukf', 'rukf', 'irukf'} <= set(ESTIMATORS)
    est = FrictionEstimator(FrictionEstimatorConfig(estimator='irukf', horizon=6, iterations=3))
    assert isinstance(est.filter, IteratedWindowUKF)
    assert (est.filter.horizon, est.filter.iterations) == (6, 3)
    assert FrictionEstimatorConfig().iterations == 2
    for bad in (0, -1, 1.5, True, '2'):
        with pytest.raises(ValueError, match='iterations'):
            FrictionEstimatorConfig(iterations=bad)
    assert FrictionEstimatorConfig.from_mapping({'estimator': 'IRUKF', 'iterations': 3}).estimator == 'irukf'


def test_one_iteration_reproduces_the_ukf_estimator():
    stamps, angles, torques = samples()
    ukf = FrictionEstimator(FrictionEstimatorConfig(estimator='ukf')).run(stamps, angles, torques)
    ours = FrictionEstimator(FrictionEstimatorConfig(estimator='irukf', iterations=1)).run(stamps, angles, torques)
    np.testing.assert_allclose(ours, ukf, rtol=0, atol=1e-12)


def test_batched_inputs_give_the_per_transition_result():
    """The window's transitions in one process-model call (torques per column) equal one call each."""
    stamps, angles, torques = samples(regular=True)
    config = FrictionEstimatorConfig(estimator='irukf', iterations=3)
    batched = FrictionEstimator(config)
    single = FrictionEstimator(config)
    single.filter._input_batch = None          # falls back to one fx call per transition
    a = batched.run(stamps, angles, torques)
    b = single.run(stamps, angles, torques)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_batch_motor_inputs():
    torque, dt = batch_motor_inputs([(0.1, 1e-3), (0.2, 1e-3 * (1 + 1e-12)), (0.3, 1e-3)], 2)
    np.testing.assert_array_equal(torque, [0.1, 0.1, 0.2, 0.2, 0.3, 0.3])
    assert dt == 1e-3
    assert batch_motor_inputs([(0.1, 1e-3), (0.2, 2e-3)], 2) is None


@pytest.mark.parametrize('estimator', ['irukf', 'rukf', 'ukf'])
def test_retune_keeps_the_whole_state(estimator):
    """After retune the mean, covariance (with its correlations), window, step count and last stamp are
    those before it; the next steps equal a twin that was fed the new Q per step (and, for the UKF whose
    state is only mean and covariance, a UKF rebuilt from that state with the new noise)."""
    stamps, angles, torques = samples()
    config = FrictionEstimatorConfig(estimator=estimator)
    est, twin = FrictionEstimator(config), FrictionEstimator(config)
    est.run(stamps[:40], angles[:40], torques[:40])
    twin.run(stamps[:40], angles[:40], torques[:40])
    mean, cov = est.filter.mean.copy(), est.filter.cov.copy()
    window = est.filter.window() if estimator != 'ukf' else None
    new = config.replace(alpha_noise_density=(1e-3, 2e-5, 1e-5), velocity_noise_density=0.05)
    est.retune(new)
    assert est.config == new and est.steps == 40 and est.last_stamp == stamps[39]
    np.testing.assert_array_equal(est.filter.mean, mean)
    np.testing.assert_array_equal(est.filter.cov, cov)
    if window is not None:
        np.testing.assert_array_equal(est.filter.window().means, window.means)
        np.testing.assert_array_equal(est.filter.window().cov, window.cov)
    model = MotorProcessModel(q_theta=new.angle_noise_density, q_omega=new.velocity_noise_density,
                              q_alpha=new.alpha_noise_density)
    for k in range(40, 60):
        dt = stamps[k] - stamps[k - 1]
        got = est.step(stamps[k], angles[k], torques[k])
        want = twin.filter.step(np.array([angles[k]]), u=(float(torques[k]), float(dt)), Q=model.process_noise(dt))
        np.testing.assert_allclose([got.theta, got.omega, *got.alpha], want.mean, rtol=0, atol=1e-12)
    if estimator == 'ukf':   # measurement noise too: a UKF rebuilt from the full state with the new R
        est2 = new.replace(measurement_variance=4e-6)
        state = (est.filter.mean.copy(), est.filter.cov.copy())
        est.retune(est2)
        rebuilt = UnscentedKalmanFilter(fx=est.process_model, measurement_matrix=[[1, 0, 0, 0, 0]],
                                        Q=model.process_noise(1e-3), R=[[4e-6]], x0=state[0], P0=state[1])
        dt = stamps[60] - stamps[59]
        got = est.step(stamps[60], angles[60], torques[60])
        want = rebuilt.step([angles[60]], u=(float(torques[60]), float(dt)), Q=model.process_noise(dt))
        np.testing.assert_allclose([got.theta, got.omega, *got.alpha], want.mean, rtol=0, atol=1e-12)


def test_retune_rejects_anything_but_noise_and_changes_nothing():
    est = FrictionEstimator(FrictionEstimatorConfig(estimator='irukf'))
    stamps, angles, torques = samples(10)
    est.run(stamps, angles, torques)
    mean = est.filter.mean.copy()
    with pytest.raises(ValueError, match='horizon'):
        est.retune(est.config.replace(horizon=8, alpha_noise_density=(1e-3, 1e-3, 1e-3)))
    with pytest.raises(ValueError, match='config'):
        est.retune({'alpha_noise_density': [1, 1, 1]})
    assert est.config.horizon == 4 and est.config.alpha_noise_density == (1e-4, 1e-4, 1e-6)
    np.testing.assert_array_equal(est.filter.mean, mean)
    assert math.isfinite(est.step(stamps[-1] + 1e-3, 0.0, 0.0).theta)
