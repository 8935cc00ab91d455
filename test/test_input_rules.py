"""The estimator's input rules (rukf_ros.motor_estimator.input_rules): one table of stamp sequences and the
decisions they must give; resets re-initialised from the data (a cold start at any |omega| <= 50 rad/s and
every kind of reset mid-run, against the simulated plant); outliers gated and counted, a filter error reset
at once; counters that add up and do not grow with the square of the time; the health level; the
chi-square band against scipy; the reference run all OK."""
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from numpy.linalg import LinAlgError
from scipy.stats import chi2

from rukf_ros.bag.reader import BagReader
from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.motor_estimator import input_rules as ir
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.input_rules import InputRules, InputRuleSettings, StampRules

MS = 1_000_000
DT = 1e-3
REFERENCE = Path(__file__).resolve().parents[1] / 'bags' / 'reference_run'


def rules_for(estimator='ukf', **settings):
    return InputRules(FrictionEstimator(FrictionEstimatorConfig(estimator=estimator)), InputRuleSettings(**settings))


def balanced(rules):
    return rules.received == rules.used + sum(rules.dropped.values()) + rules.held


# name, stamps (ms), estimates answered per sample (ms), drops, resets, missed samples
STAMP_TABLE = [
    ('in order', [0, 1, 2, 3], [[0], [1], [2], [3]], {}, {}, 0),
    ('duplicate', [0, 1, 1, 2], [[0], [1], [], [2]], {'duplicate_stamp': 1}, {}, 0),
    ('reordered within threshold', [0, 1, 3, 2, 4], [[0], [1], [3], [], [4]], {'out_of_order': 1}, {}, 1),
    ('time jump back, confirmed', [1000, 1001, 500, 501, 502], [[1000], [1001], [], [500, 501], [502]], {},
     {'time_jump': 1}, 0),
    ('ros2 topic pub stamp 0 in a stream', [5000, 5001, 0, 5002], [[5000], [5001], [], [5002]],
     {'stamp_outlier': 1}, {}, 0),
    ('a stamp in 2038 in a stream', [5000, 5001, 2_147_483_647_000, 5002], [[5000], [5001], [], [5002]],
     {'stamp_outlier': 1}, {}, 0),
    ('two strays, far from each other', [5000, 0, 9_000_000_000, 5001], [[5000], [], [], [5001]],
     {'stamp_outlier': 2}, {}, 0),
    ('gap beyond max_gap, confirmed', [0, 1, 40_001, 40_002], [[0], [1], [], [40_001, 40_002]], {}, {'gap': 1}, 0),
    ('gap within max_gap is bridged', [0, 1, 10], [[0], [1], [10]], {}, {}, 8),
    ('burst loss shows in the missed count', list(range(10)) + list(range(100, 110)),
     [[k] for k in list(range(10)) + list(range(100, 110))], {}, {}, 90),
    ('duplicate of a held stamp', [1000, 1001, 0, 0, 1], [[1000], [1001], [], [], [0, 1]], {'duplicate_stamp': 1},
     {'time_jump': 1}, 0),
    ('held stamp never confirmed', [1000, 1001, 0], [[1000], [1001], []], {}, {}, 0),
    ('first sample of a stream at stamp 0', [0, 1, 2], [[0], [1], [2]], {}, {}, 0),
    ('ros2 topic pub stamp 0, then a wall-clock stream: one reset', [0, 1_765_000_000_000, 1_765_000_000_001],
     [[0], [], [1_765_000_000_000, 1_765_000_000_001]], {}, {'gap': 1}, 0),
]


@pytest.mark.parametrize('name, stamps, answered, drops, resets, missed', STAMP_TABLE, ids=[r[0] for r in STAMP_TABLE])
def test_stamp_sequences_give_the_documented_decisions(name, stamps, answered, drops, resets, missed):
    rules = rules_for()
    got = [[e.stamp_ns // MS for e in rules.sample(s * MS, 0.0, tag=s)] for s in stamps]
    assert got == answered
    assert dict(rules.dropped) == drops and dict(rules.resets) == resets and rules.samples_missed == missed
    assert balanced(rules)
    # The stamp part alone (what lock-step play runs) answers the same samples.
    alone = StampRules(0.1, 30.0, DT)
    used = [[a[1] // MS for a in alone.offer(s * MS) if a[0] == ir.USE] for s in stamps]
    assert used == answered


def test_time_origin_restarts_with_the_filter():
    rules = rules_for()
    for s in (1000, 1001, 500, 501):
        rules.sample(s * MS, 0.0)
    assert rules.epoch_ns == 500 * MS and rules.previous_ns == 501 * MS


def test_sample_k_is_paired_with_the_command_of_the_previous_used_sample():
    config = FrictionEstimatorConfig(estimator='ukf')
    rules = InputRules(FrictionEstimator(config))
    core = FrictionEstimator(config)
    rules.torque(0, 9.0)                       # before any sample: the latest command, for the first one
    first = rules.sample(0, 0.0)[0].values
    assert first == core.step_values(0.0, 0.0, 9.0)
    rules.torque(0, 0.5)                       # the command answering sample 0
    rules.torque(2 * MS, 7.0)                  # a later one: the latest, but not the pair of sample 1
    assert rules.sample(1 * MS, 0.001)[0].values == core.step_values(1e-3, 0.001, 0.5)
    assert rules.sample(1 * MS, 0.001) == []   # duplicate
    # No command stamped 1 ms: the latest one, counted.
    assert rules.sample(2 * MS, 0.002)[0].values == core.step_values(2e-3, 0.002, 7.0)
    assert rules.torque_unmatched == 1 and not rules.awaiting_torque(3 * MS)   # stops waiting
    assert rules.torque(3 * MS, math.nan) == 'non_finite' and rules.torque(3 * MS, 1e30) == 'implausible_value'


def test_settings_are_bounded():
    with pytest.raises(ValueError, match='max_gap'):
        InputRuleSettings(max_gap=1e6)
    with pytest.raises(ValueError, match='time_jump_threshold'):
        InputRuleSettings(time_jump_threshold=0.0)
    with pytest.raises(ValueError, match='nis_gate'):
        InputRuleSettings(nis_gate=math.nan)
    assert InputRuleSettings(max_gap=ir.MAX_GAP_LIMIT).max_gap == 60.0


# -- against the plant -------------------------------------------------------------------------------
class Run:
    """The plant under a known torque, the encoder, and the rules fed in the closed loop's order."""

    def __init__(self, omega0, theta0=0.0, estimator='rukf'):
        self.plant = MotorPlant(MotorParameters(), substep=1e-4)
        self.plant.reset(theta=theta0, omega=omega0)
        self.encoder = Encoder(4096)
        self.rules = InputRules(FrictionEstimator(FrictionEstimatorConfig(estimator=estimator)))
        self.k = 0
        self.offset = 0       # ns added to the stamps from now on (a jump in the stamps alone)
        self.errors = []      # (sample index, |theta error|, |omega error|) per estimate

    def step(self, stamp_ns=None, angle=None):
        k = self.k
        stamp = k * MS + self.offset if stamp_ns is None else stamp_ns
        theta, omega = self.plant.theta, self.plant.omega
        measured = float(self.encoder.measure(theta)) if angle is None else angle
        for e in self.rules.sample(stamp, measured):
            if e.stamp_ns == stamp:
                self.errors.append((k, abs(e.values[0] - theta), abs(e.values[1] - omega)))
        torque = 0.9 * math.sin(2 * math.pi * k / 150.0)
        self.rules.torque(stamp, torque)
        self.plant.advance(torque, DT)
        self.k += 1

    def within_spec_from(self, k0):
        late = [(k, t, w) for k, t, w in self.errors if k >= k0]
        assert late, 'no estimates'
        return all(t <= ir.SPEC['theta'] and w <= ir.SPEC['omega'] for _, t, w in late)


OMEGAS = sorted(set(np.linspace(-50.0, 50.0, 21).tolist()) | {-1.0, 1.0, 2.0, -7.3, 12.5})


@pytest.mark.parametrize('estimator', ['rukf', 'ukf'])
def test_a_cold_start_at_any_speed_up_to_50_rad_s_is_within_spec_after_the_bound(estimator):
    rng = np.random.default_rng(7)
    for omega0 in OMEGAS:
        run = Run(omega0, theta0=float(rng.uniform(-math.pi, math.pi)), estimator=estimator)
        for _ in range(ir.SETTLE_SAMPLES + 150):
            run.step()
        assert run.within_spec_from(ir.SETTLE_SAMPLES), (omega0, run.rules.counts())
        assert balanced(run.rules)


def test_the_start_check_is_what_recovers_a_fast_start_with_a_matching_angle():
    run = Run(12.0, theta0=0.0, estimator='ukf')
    for _ in range(ir.SETTLE_SAMPLES + 150):
        run.step()
    assert run.rules.resets == {'start_mismatch': 1} and run.within_spec_from(ir.SETTLE_SAMPLES)
    at_rest = Run(0.0)
    for _ in range(300):
        at_rest.step()
    assert at_rest.rules.resets == {} and at_rest.within_spec_from(0)


def _mid_run(disturb, estimator='ukf', omega0=25.0):
    """Run 200 samples from omega0 (settled), disturb, then SETTLE_SAMPLES + 100 more; the run."""
    run = Run(omega0, estimator=estimator)
    for _ in range(200):
        run.step()
    start, before = run.k, dict(run.rules.resets)
    disturb(run)
    for _ in range(ir.SETTLE_SAMPLES + 100):
        run.step()
    return run, start, before


def _stamps_jump_back(run):
    # 0.2 s back in the stamps alone, the motor keeps going: every later sample is 0.2 s earlier.
    run.offset = -200 * MS
    run.step()


def _gap(run):
    # 40 s without samples (the motor keeps spinning under the same torque pattern).
    for _ in range(40_000):
        run.plant.advance(0.9 * math.sin(2 * math.pi * run.k / 150.0), DT)
        run.k += 1


def _wild_angles(run):
    for _ in range(ir.LOST_AFTER):
        run.step(angle=run.plant.theta + 5.0e2)


def _filter_error(run):
    original = run.rules.estimator.step_values

    def broken(*args):
        run.rules.estimator.step_values = original
        raise LinAlgError('not positive definite')
    run.rules.estimator.step_values = broken
    run.step()


def _non_finite_estimate(run):
    original = run.rules.estimator.step_values

    def overflow(*args):
        run.rules.estimator.step_values = original
        values = original(*args)
        return (values[0], math.inf, *values[2:])
    run.rules.estimator.step_values = overflow
    run.step()


@pytest.mark.parametrize('disturb, cause', [(_stamps_jump_back, 'time_jump'), (_gap, 'gap'), (_wild_angles, 'lost'),
                                            (_filter_error, 'filter_error'),
                                            (_non_finite_estimate, 'non_finite_estimate')])
def test_every_reset_mid_run_re_initialises_from_the_data(disturb, cause):
    for omega0 in (-40.0, 25.0):
        run, start, before = _mid_run(disturb, omega0=omega0)
        caused = run.rules.resets - Counter(before)
        # (wild samples are in the data the filter re-initialises from: it may take it twice)
        assert set(caused) == {cause} and (caused[cause] == 1 or cause == 'lost'), run.rules.counts()
        assert run.within_spec_from(start + ir.SETTLE_SAMPLES), (cause, omega0)
        assert balanced(run.rules)


def test_a_single_absurd_angle_is_gated_counted_and_forgotten():
    run = Run(5.0, estimator='rukf')
    for _ in range(200):
        run.step()
    run.step(angle=1e8)                         # finite, plausible as a number, absurd as a sample
    for _ in range(100):
        run.step()
    assert run.rules.dropped == {'outlier': 1} and run.rules.resets == {'start_mismatch': 1}
    assert run.within_spec_from(150)
    run.step(angle=2e9)                         # beyond ANGLE_LIMIT: refused before the filter
    assert run.rules.dropped['implausible_value'] == 1 and balanced(run.rules)


def test_a_filter_that_rejects_everything_is_an_error_and_the_counts_stay_linear():
    rules = rules_for(nis_gate=1e-12, lost_after=10 ** 9)
    assert rules.health()[0] == 'ok' and rules.nis_mean is None
    for k in range(2000):
        rules.sample(k * MS, 0.5 + 0.001 * k)
    assert rules.used == 0 and rules.dropped == {'outlier': 2000}
    assert rules.samples_missed == 0           # the stream had no gap (was 1 999 000: quadratic)
    level, message = rules.health()
    assert level == 'error' and 'rejecting' in message


def test_health_warns_when_the_nis_stays_out_of_its_band():
    # Told the encoder is 30x more precise than it is: NIS about 30 everywhere, never gated.
    config = FrictionEstimatorConfig(estimator='ukf', measurement_variance=(2 * math.pi / 4096) ** 2 / 12 / 30)
    rules = InputRules(FrictionEstimator(config))
    run = Run(3.0)
    run.rules = rules
    levels = []
    for _ in range(2 * ir.NIS_WINDOW + 50):
        run.step()
        levels.append(rules.health()[0])
    assert 'warn' not in levels[:ir.NIS_WINDOW]          # patience: the window must fill, then stay out
    assert levels[-1] == 'warn' and rules.nis_mean > 5 and not rules.dropped


def test_nis_band_matches_the_chi_square_quantiles():
    for samples in (100, 1000, 10_000):
        lo, hi = ir.nis_band(samples)
        exact = chi2.ppf([5e-4, 1 - 5e-4], samples) / samples
        np.testing.assert_allclose([lo, hi], exact, rtol=2e-3)


@pytest.mark.parametrize('estimator', ['rukf', 'ukf'])
def test_the_reference_run_is_healthy_throughout(estimator):
    series = BagReader(REFERENCE).joint_states(['/motor/encoder', '/motor/torque_command'])
    encoder, torque = series['/motor/encoder'], series['/motor/torque_command']
    rules = InputRules(FrictionEstimator(FrictionEstimatorConfig(estimator=estimator)),
                       InputRuleSettings(torque_history=None))
    for stamp, effort in zip(torque.stamp_ns.tolist(), torque.effort[:, 0].tolist()):
        rules.torque(stamp, effort, latest=False)
    levels = set()
    for stamp, angle in zip(encoder.stamp_ns.tolist()[:8000], encoder.position[:8000, 0].tolist()):
        rules.sample(stamp, angle)
        levels.add(rules.health()[0])
    assert levels == {'ok'} and rules.used == 8000 and not rules.resets
    assert ir.nis_band()[0] < rules.nis_mean < ir.nis_band()[1]
