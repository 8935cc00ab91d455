"""Robot streams at any rate: the input rules count missed samples against the stream's own interval (learned
from its stamps, jitter and all), and the estimate at 100, 250, 500 Hz is as good as the same motion sampled at
1 kHz predicts (the filter steps by the stamps; only the counting assumed 1 kHz). Issue: a 200 Hz stream with
every sample received reported 15 738 samples missed against 3741 estimates."""
import math

import numpy as np
import pytest

from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.input_rules import InputRules, InputRuleSettings
from rukf_ros.motor_estimator.stamp_rules import StampRules

SECONDS = 5.0
JITTER = 0.15     # each stamp within +-15 % of a period of its nominal time
LOST = 0.03       # of the samples never arrive


def _stream(rate: float, seconds: float = SECONDS, seed: int = 3):
    """(stamp ns, encoder angle, torque applied over the interval before, true omega) of a jittered stream
    with LOST of its samples missing; and how many are missing."""
    rng = np.random.default_rng(seed)
    plant = MotorPlant(MotorParameters(), substep=1e-4)
    encoder = Encoder(4096)
    period = 1.0 / rate
    t, applied, k, lost, samples = 0.0, 0.0, 0, 0, []
    while t < seconds:
        following = (k + 1 + rng.uniform(-JITTER, JITTER)) * period
        if k > 10 and rng.random() < LOST:
            lost += 1
        else:
            samples.append((int(round((5.0 + t) * 1e9)), float(encoder.measure(plant.theta)), applied,
                            plant.omega))
        applied = 0.9 * math.sin(2 * math.pi * t / 2.0) + 0.3 * math.sin(2 * math.pi * 3.1 * t)
        plant.advance(applied, following - t)
        t, k = following, k + 1
    return samples, lost


def _run(rate: float, **settings):
    samples, lost = _stream(rate)
    rules = InputRules(FrictionEstimator(FrictionEstimatorConfig(estimator='ukf')), InputRuleSettings(**settings))
    errors, last = [], None
    for stamp, angle, applied, omega in samples:
        for estimate in rules.sample(stamp, angle, applied=applied):
            errors.append(estimate.values[1] - omega)
            last = estimate
    omega_rms = float(np.sqrt(np.mean(np.square(errors[len(errors) // 5:]))))
    return rules, lost, omega_rms, last


@pytest.fixture(scope='module')
def at_1khz():
    return _run(1000.0)


@pytest.mark.parametrize('rate', [100.0, 250.0, 500.0, 1000.0])
def test_missed_samples_are_counted_against_the_streams_own_interval(rate, at_1khz):
    rules, lost, omega_rms, last = _run(rate) if rate != 1000.0 else at_1khz
    assert rules.samples_missed == lost, (rules.samples_missed, lost)
    assert rules.input_interval == pytest.approx(1.0 / rate, rel=0.03)
    assert not rules.resets and not rules.dropped
    # As good as 1 kHz predicts: velocity error within sqrt(1000/rate) of 1 kHz's (white measurement noise
    # averages over sqrt(samples)); alpha within 4 reported stds of the truth, the stds as 1 kHz predicts.
    _, _, omega_rms_1k, last_1k = at_1khz
    factor = math.sqrt(1000.0 / rate)
    assert omega_rms <= 1.5 * factor * omega_rms_1k, (omega_rms, omega_rms_1k)
    alpha, alpha_std = np.array(last.values[6:9]), np.array(last.values[9:12])
    np.testing.assert_array_less(np.abs(alpha - (0.3, 0.2, 0.02)), 4 * alpha_std + 1e-3)
    np.testing.assert_array_less(alpha_std, 1.5 * factor * np.array(last_1k.values[9:12]))


def test_a_fixed_input_period_counts_against_it():
    rules = StampRules(0.1, 30.0, 0.004)
    missed = [action[3] for k in range(20) for action in rules.offer(k * 8_000_000)]
    assert sum(missed) == 19 and rules.interval == pytest.approx(0.004)


def test_the_first_step_counts_nothing_and_a_lost_minority_does_not_move_the_interval():
    rules = StampRules(0.1, 30.0)
    assert rules.interval is None
    stamps = [0, 30_000_000, 40_000_000, 50_000_000, 80_000_000]   # the first step: no interval to count against
    assert [a[3] for s in stamps for a in rules.offer(s)] == [0, 0, 0, 0, 2]
    for k in range(6, 60):
        rules.offer(k * 10_000_000 if k % 5 else k * 10_000_000 + 1)
    assert rules.interval == pytest.approx(0.01, rel=1e-6)
