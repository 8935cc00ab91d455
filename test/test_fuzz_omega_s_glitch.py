"""Property-based fuzzing of the estimator with omega_s estimated through effort glitches (issue 23 item 6): the
reported effort scaled (negated, x3, zeroed, anything in [-5, 5]) over a random stretch of a 3 s stream, with a
short memory so that the variance floor and the mean's return to the prior act within the stream (each move
restarts the filter) and short bound-escape trials (a challenger restarted off a bound runs beside the estimate and
may take over). For every filter: no step raises, every estimate is finite, omega_s_hat stays within its bounds
and the alphas, kept >= 0 with omega_s estimated, never go below 0."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig

SAMPLES = 3000
DT = 1e-3


@pytest.fixture(scope='module')
def stream():
    """Encoder angles and the torque applied after each sample, an open-loop drive through the Stribeck range."""
    plant = MotorPlant(MotorParameters(), substep=2e-4)
    plant.reset(theta=0.0, omega=0.0)
    encoder = Encoder(4096)
    angles, torques = np.empty(SAMPLES), np.empty(SAMPLES)
    for k in range(SAMPLES):
        torques[k] = 1.2 * math.sin(2 * math.pi * k / 700.0) + 0.4 * math.sin(2 * math.pi * k / 90.0)
        angles[k] = float(encoder.measure(plant.theta))
        plant.advance(torques[k], DT)
    return angles, torques


@settings(max_examples=24, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(estimator=st.sampled_from(['ukf', 'rukf', 'irukf']),
       scale=st.one_of(st.sampled_from([-1.0, 3.0, 0.0, -3.0]), st.floats(-5.0, 5.0)),
       start=st.integers(0, SAMPLES - 1), length=st.integers(1, 2000),
       initial=st.sampled_from([0.01, 2.4, 1e-3, 100.0]), memory=st.sampled_from([0.05, 0.2, 0.5]),
       constrain=st.booleans(), trial=st.sampled_from([0.0, 1.0, 1.4]))
def test_effort_glitches_never_break_the_estimate(stream, estimator, scale, start, length, initial, memory,
                                                  constrain, trial):
    angles, torques = stream
    config = FrictionEstimatorConfig(estimator=estimator, estimate_omega_s=True, omega_s=initial,
                                     log_omega_s_memory=memory, constrain_alpha=constrain,
                                     omega_s_escape_trial=trial)
    est = FrictionEstimator(config)
    reported = torques.copy()
    reported[start:start + length] *= scale
    previous = 0.0
    for k in range(SAMPLES):
        e = est.step(k * DT, angles[k], previous)
        previous = reported[k]
        values = [e.theta, e.omega, e.friction_torque, e.theta_std, e.omega_std, e.friction_std, *e.alpha,
                  *e.alpha_std, e.omega_s, e.omega_s_std]
        assert all(math.isfinite(v) for v in values), (k, values)
        assert config.omega_s_min * (1 - 1e-9) <= e.omega_s <= config.omega_s_max * (1 + 1e-9), (k, e.omega_s)
        assert np.all(e.alpha >= -1e-12), (k, e.alpha)
