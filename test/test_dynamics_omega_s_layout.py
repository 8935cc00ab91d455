"""The process-model layout that estimates the Stribeck velocity (state row 5 = log omega_s).

Proofs: with log omega_s held at log(w) in every column, F equals the fixed-omega_s model with omega_s = w
(per column, so different columns may carry different omega_s); the fast path equals the same model on the
general FilippovSystem; log omega_s is a random walk (copied by F, drift only in Q); extreme values stay finite.
"""
import math

import numpy as np
import pytest

from rukf_ros.dynamics import MotorProcessModel
from rukf_ros.dynamics.process_model import LOG_OMEGA_S_LIMIT

LAYOUT = 'theta_omega_alpha_log_omega_s'


def _columns(rng, m):
    theta = rng.normal(0.0, 3.0, m)
    omega = rng.normal(0.0, 2.0, m)
    omega[: m // 4] = rng.normal(0.0, 1e-4, m // 4)             # some on the stick band
    alpha = np.abs(rng.normal([[0.3], [0.2], [0.02]], [[0.1], [0.1], [0.01]], (3, m)))
    return np.vstack([theta, omega, alpha])


@pytest.mark.parametrize('omega_s', [2.4, 0.01, 7.0])
def test_held_omega_s_equals_the_fixed_omega_s_model(omega_s):
    rng = np.random.default_rng(3)
    X5 = _columns(rng, 33)
    X6 = np.vstack([X5, np.full(33, math.log(omega_s))])
    fixed = MotorProcessModel(omega_s=omega_s)
    estimated = MotorProcessModel(layout=LAYOUT)
    for u in (0.0, 0.35, -0.6, (0.2, 0.013)):
        out = estimated(X6, u)
        np.testing.assert_allclose(out[:5], fixed(X5, u), rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(out[5], X6[5])
    np.testing.assert_allclose(estimated.friction(X6), fixed.friction(X5), rtol=1e-12, atol=1e-15)


def test_each_column_uses_its_own_omega_s():
    rng = np.random.default_rng(4)
    X5 = _columns(rng, 12)
    values = np.geomspace(0.01, 10.0, 12)
    X6 = np.vstack([X5, np.log(values)])
    out = MotorProcessModel(layout=LAYOUT)(X6, 0.4)
    for j, w in enumerate(values):
        np.testing.assert_allclose(out[:5, j], MotorProcessModel(omega_s=w)(X5[:, j:j + 1], 0.4)[:, 0],
                                   rtol=1e-12, atol=1e-15)


def test_fast_path_equals_general_filippov_field():
    model = MotorProcessModel(layout=LAYOUT)
    system = model.filippov_system()
    rng = np.random.default_rng(5)
    X = np.vstack([_columns(rng, 41), rng.normal(math.log(2.4), 1.0, 41)])
    sliding = 0
    for u in (0.0, 0.2, -0.45, 0.7):
        evaluation = system.evaluate(X, 0.0, u)
        np.testing.assert_allclose(model(X, u), X + model.dt * evaluation.field, rtol=1e-12, atol=1e-14)
        sliding += evaluation.sliding.sum()
    assert sliding > 5


def test_noise_shapes_and_random_walk_rate():
    model = MotorProcessModel(layout=LAYOUT, q_log_omega_s=2e-3)
    Q = model.process_noise(0.5)
    assert Q.shape == (6, 6) and Q[5, 5] == pytest.approx(1e-3) and np.count_nonzero(Q[5, :5]) == 0
    np.testing.assert_allclose(Q[:5, :5], MotorProcessModel().process_noise(0.5))
    assert model.state_names[-1] == 'log_omega_s' and model.n == 6
    np.testing.assert_array_equal(model.measurement_matrix, np.eye(1, 6))


def test_extreme_log_omega_s_stays_finite():
    rng = np.random.default_rng(6)
    X = np.vstack([_columns(rng, 8), [-1e3, -50.0, -LOG_OMEGA_S_LIMIT, 0.0, LOG_OMEGA_S_LIMIT, 50.0, 1e3, 700.0]])
    X[1, :4] = 0.0                                              # omega = 0 where omega_s is tiny
    out = MotorProcessModel(layout=LAYOUT)(X, 0.3)
    assert np.all(np.isfinite(out))
    assert np.all(np.isfinite(MotorProcessModel(layout=LAYOUT).friction(X)))


def test_bad_rate_and_state_shape_are_refused():
    with pytest.raises(ValueError, match='q_log_omega_s'):
        MotorProcessModel(layout=LAYOUT, q_log_omega_s=-1.0)
    with pytest.raises(ValueError, match=r"shape \(6, m\)"):
        MotorProcessModel(layout=LAYOUT)(np.zeros((5, 3)), 0.0)
