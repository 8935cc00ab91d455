"""FrictionEstimator.step_values / run against a loop of step(): the same numbers to the last bit
(irregular stamps, so Q(dt) and the process model's sub-steps vary), and the same state after a row
that step() rejects."""
import math

import numpy as np
import pytest

from rukf_ros.motor_estimator.friction_estimator import ESTIMATE_COLUMNS, FrictionEstimator, FrictionEstimatorConfig


def samples(count=400, seed=3):
    rng = np.random.default_rng(seed)
    dt = np.full(count, 1e-3)
    dt[::37] = 2e-3          # a missed sample
    dt[::91] = 5.3e-3        # a gap: sub-stepped prediction
    dt += rng.uniform(-1e-12, 1e-12, count)   # stamp round-off around the nominal step
    stamps = 0.25 + np.cumsum(dt)
    angles = 0.5 * np.sin(2 * np.pi * stamps) + rng.normal(0, 1e-3, count)
    torques = 0.4 * np.cos(2 * np.pi * stamps)
    return stamps, angles, torques


def step_rows(estimator, stamps, angles, torques):
    rows = []
    for s, a, u in zip(stamps, angles, torques):
        e = estimator.step(s, a, u)
        rows.append([e.theta, e.omega, e.friction_torque, e.theta_std, e.omega_std, e.friction_std,
                     *e.alpha, *e.alpha_std])
    return np.array(rows)


@pytest.mark.parametrize('config', [FrictionEstimatorConfig(), FrictionEstimatorConfig(estimator='ukf'),
                                    FrictionEstimatorConfig(horizon=2, omega_s=1.1)])
def test_run_equals_a_step_loop_bit_for_bit(config):
    stamps, angles, torques = samples()
    expected = step_rows(FrictionEstimator(config), stamps, angles, torques)
    batch = FrictionEstimator(config)
    got = batch.run(stamps, angles, torques)
    assert got.shape == (len(stamps), len(ESTIMATE_COLUMNS))
    assert np.array_equal(got.view(np.int64), expected.view(np.int64))   # bits, not a tolerance
    assert batch.steps == len(stamps) and batch.last_stamp == stamps[-1]
    one = FrictionEstimator(config)
    assert [list(one.step_values(*r)) for r in zip(stamps[:5], angles[:5], torques[:5])] == expected[:5].tolist()


@pytest.mark.parametrize('bad, message', [('stamp_back', 'not after the previous stamp'),
                                          ('nan_angle', 'angle must be finite'),
                                          ('inf_torque', 'torque must be finite')])
def test_a_bad_row_stops_run_where_step_would_refuse(bad, message):
    stamps, angles, torques = (v.copy() for v in samples(120))
    k = 70
    if bad == 'stamp_back':
        stamps[k] = stamps[k - 2]
    elif bad == 'nan_angle':
        angles[k] = math.nan
    else:
        torques[k] = math.inf
    reference = FrictionEstimator()
    expected = step_rows(reference, stamps[:k], angles[:k], torques[:k])
    with pytest.raises(ValueError, match=message):
        reference.step(stamps[k], angles[k], torques[k])
    batch = FrictionEstimator()
    out = np.full((len(stamps), len(ESTIMATE_COLUMNS)), np.nan)
    with pytest.raises(ValueError, match=rf'^row {k}: .*{message}'):
        batch.run(stamps, angles, torques, out=out)
    assert np.array_equal(out[:k], expected) and np.all(np.isnan(out[k:]))
    # both continue from the same state with the rows after the bad one
    rest = slice(k + 1, None)
    assert np.array_equal(batch.run(stamps[rest], angles[rest], torques[rest]),
                          step_rows(reference, stamps[rest], angles[rest], torques[rest]))


def test_run_refuses_mismatched_inputs_unchanged():
    estimator = FrictionEstimator()
    with pytest.raises(ValueError, match='1-D of one length'):
        estimator.run(np.zeros(3), np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match='out must have shape'):
        estimator.run(np.arange(1, 4) * 1e-3, np.zeros(3), np.zeros(3), out=np.empty((3, 5)))
    assert estimator.steps == 0 and estimator.last_stamp is None
