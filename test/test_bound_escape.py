"""Leaving a bound of omega_s (issue 23 item 6): the challenger trial of bound_escape.py — its likelihood, when it
starts and from where, that it decides by the data, that it never changes what is published unless it wins, and
the closed loops where the default estimator stayed at omega_s = 100 after an effort glitch."""
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.stats import norm

from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.motor_estimator.bound_escape import AT_BOUND, BoundEscape, _log_likelihood
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.input_rules import InputRules

LOG_BOUNDS = (math.log(1e-3), math.log(1e2))
PRIOR_MEAN = np.array([0.0, 0.0, 0.15, 0.1, 0.01, math.log(2.4)])
PRIOR_COV = np.diag([1e-2, 1.0, 0.1, 0.1, 0.01, 2.75 ** 2])


@pytest.mark.parametrize('innovation, variance', [(0.3, 0.04), (-2e-3, 1e-6), (5.0, 2.0)])
def test_the_score_is_the_gaussian_log_density_of_the_innovation(innovation, variance):
    filt = SimpleNamespace(last_nis=innovation ** 2 / variance, last_innovation=np.array([innovation]))
    expected = norm.logpdf(innovation, scale=math.sqrt(variance))
    assert _log_likelihood(filt) == pytest.approx(expected, rel=1e-12)


class _Filter:
    def __init__(self, mean):
        self.mean, self.cov = np.array(mean, dtype=float), np.diag([1e-4, 1e-2, 1e-3, 1e-3, 1e-4, 1e-2])
        self.last_nis, self.last_innovation = math.nan, np.array([math.nan])

    def answer(self, innovation, variance=1.0):
        self.last_nis, self.last_innovation = innovation ** 2 / variance, np.array([innovation])


class _Challenger:
    """An estimator whose innovations are ``size`` times a unit-variance sequence."""
    made = []

    def __init__(self, size):
        self.size, self.filter, self.started = size, None, None
        _Challenger.made.append(self)

    def reset(self, x0, P0):
        self.filter, self.P0 = _Filter(x0), np.array(P0)

    def resume_after(self, other):
        self.started = other

    def step_values(self, stamp, angle, torque):
        self.filter.answer(self.size * math.sin(37.0 * stamp))


def _trial(challenger_size, incumbent_log_omega_s=LOG_BOUNDS[1], prior=PRIOR_MEAN, seconds=60.0, dt=0.01):
    """Run a BoundEscape for ``seconds`` beside an incumbent at ``incumbent_log_omega_s`` whose innovations are
    ``sin(37 t)`` (unit variance); the escape, the incumbent, and the stamps at which challengers won."""
    _Challenger.made = []
    escape = BoundEscape(lambda: _Challenger(challenger_size), LOG_BOUNDS, prior, PRIOR_COV, dwell=5.0, trial=4.0)
    incumbent = SimpleNamespace(filter=_Filter([0.5, 1.5, -1.4, 1.8, 0.01, incumbent_log_omega_s]))
    won = []
    for stamp in np.arange(0.0, seconds, dt):
        incumbent.filter.answer(math.sin(37.0 * stamp))
        winner = escape.after_step(stamp, 0.0, 0.0, incumbent)
        if winner is not None:          # as FrictionEstimator does: continue from the winner's filter
            incumbent.filter = winner.filter
            won.append(stamp)
    return escape, incumbent, won


def test_a_challenger_that_explains_the_data_better_takes_over():
    escape, incumbent, won = _trial(challenger_size=0.5)
    # At the bound from t = 0: the trial starts after the 5 s dwell, is decided after its 4 s.
    assert escape.trials == 1 and escape.escapes == 1 and won == [pytest.approx(9.0, abs=0.011)]
    challenger = _Challenger.made[0]
    assert challenger.started is incumbent          # its first step is predicted from the incumbent's last stamp
    assert not escape.running


def test_a_challenger_that_explains_the_data_worse_is_dropped_and_the_next_trial_waits_longer():
    escape, _, won = _trial(challenger_size=2.0, seconds=60.0)
    assert won == [] and escape.escapes == 0
    # Trials at 5 s (decided 9 s), then dwells of 10, 20 and 40 s: 19 s (decided 23 s), 43 s (47 s).
    assert escape.trials == 3


def test_an_estimate_off_the_bounds_starts_no_trial():
    inside = LOG_BOUNDS[1] - 1.01 * math.log(AT_BOUND)
    escape, _, won = _trial(challenger_size=0.1, incumbent_log_omega_s=inside)
    assert escape.trials == 0 and won == []


@pytest.mark.parametrize('at, prior_omega_s, start', [
    (LOG_BOUNDS[1], 2.4, math.log(2.4)),                  # the configured value, far from the trapping bound
    (LOG_BOUNDS[0], 0.01, 0.5 * sum(LOG_BOUNDS)),         # the biased start is within 10x of the lower bound
    (LOG_BOUNDS[0], 2.4, math.log(2.4)),
    (LOG_BOUNDS[1], 50.0, 0.5 * sum(LOG_BOUNDS)),
])
def test_the_challenger_starts_off_the_trap_with_the_prior_of_the_parameters(at, prior_omega_s, start):
    prior = PRIOR_MEAN.copy()
    prior[5] = math.log(prior_omega_s)
    escape, incumbent, _ = _trial(challenger_size=2.0, incumbent_log_omega_s=at, prior=prior, seconds=6.0)
    challenger = _Challenger.made[0]
    x0 = challenger.filter.mean
    np.testing.assert_array_equal(x0[:2], incumbent.filter.mean[:2])   # angle and velocity: the incumbent's
    np.testing.assert_array_equal(x0[2:5], prior[2:5])                  # the alphas: the prior's
    assert x0[5] == pytest.approx(start)
    np.testing.assert_array_equal(challenger.P0[:2, :2], incumbent.filter.cov[:2, :2])
    np.testing.assert_array_equal(challenger.P0[2:, 2:], PRIOR_COV[2:, 2:])
    assert not challenger.P0[:2, 2:].any()


@pytest.fixture(scope='module')
def stream():
    """Encoder angles and applied torques of an open-loop drive through the Stribeck range (8 s)."""
    plant = MotorPlant(MotorParameters(), substep=2e-4)
    plant.reset(theta=0.0, omega=0.0)
    encoder = Encoder(4096)
    samples = 8000
    angles, torques = np.empty(samples), np.empty(samples)
    for k in range(samples):
        torques[k] = 1.2 * math.sin(2 * math.pi * k / 700.0) + 0.4 * math.sin(2 * math.pi * k / 90.0)
        angles[k] = float(encoder.measure(plant.theta))
        plant.advance(torques[k], 1e-3)
    return angles, torques


@pytest.mark.parametrize('estimator', ['ukf', 'irukf'])
def test_what_is_published_is_the_incumbents_until_a_challenger_wins(stream, estimator):
    angles, torques = stream
    # Started at the upper bound with its variance pinned: the incumbent stays there, trials run every 1 s+.
    config = FrictionEstimatorConfig(estimator=estimator, estimate_omega_s=True, omega_s=100.0,
                                     log_omega_s_std=1e-3, log_omega_s_memory=0.0, omega_s_escape_trial=1.0)
    with_trials, without = FrictionEstimator(config), FrictionEstimator(config.replace(omega_s_escape_trial=0.0))
    first_win = None
    for k, (angle, torque) in enumerate(zip(angles, np.concatenate([[0.0], torques[:-1]]))):
        a = with_trials.step_values(k * 1e-3, angle, torque)
        b = without.step_values(k * 1e-3, angle, torque)
        if first_win is None and with_trials.bound_escape.escapes:
            first_win = k
        if first_win is None:
            assert a == b, k
    assert with_trials.bound_escape.trials >= 1
    print(f'{estimator}: {with_trials.bound_escape.trials} trials, first won at sample {first_win}, omega_s_hat '
          f'{with_trials.omega_s_estimate()[0]:.3g} (without trials {without.omega_s_estimate()[0]:.3g})')
    if first_win is not None:      # the data favour the truth (2.4) over the bound: the challenger keeps off it
        assert with_trials.omega_s_estimate()[0] < 100.0 / AT_BOUND


def _glitched_loop(estimator, scale, duration, **settings):
    """The paper's task (seed 0, true omega_s 2.4, estimated from 2.4) with the effort the estimator is fed scaled
    by ``scale`` for 2 s from t = 10 s, every sample through the estimator node's input rules (NIS gate, ``lost``
    resets), as the node runs it; the trace and the estimator."""
    import rukf_ros.experiment.closed_loop as closed_loop
    from rukf_ros.experiment.cli import make_config

    made = []

    class Ruled:
        def __init__(self, config):
            self.inner = FrictionEstimator(config.replace(**settings))
            self.rules = InputRules(self.inner)
            self.last = None
            made.append(self.inner)

        @property
        def filter(self):
            return self.inner.filter

        def step(self, stamp, angle, torque):
            torque = scale * torque if 10.0 <= stamp < 12.0 else torque
            out = self.rules.sample(int(round(stamp * 1e9)), angle, applied=torque)
            if out:
                v = out[-1].values
                omega_s = self.inner.omega_s_estimate()[0]
                self.last = SimpleNamespace(theta=v[0], omega=v[1], friction_torque=v[2], friction_std=v[5],
                                            alpha=np.array(v[6:9]), alpha_std=np.array(v[9:12]),
                                            nis=out[-1].nis, omega_s=omega_s, omega_s_std=0.0)
            return self.last

    original = closed_loop.FrictionEstimator
    closed_loop.FrictionEstimator = Ruled
    try:
        trace = closed_loop.run_closed_loop(make_config(estimator, omega_s=2.4, duration=duration, seed=0,
                                                        estimate_omega_s=True))
    finally:
        closed_loop.FrictionEstimator = original
    return trace, made[0]


@pytest.mark.parametrize('scale', [3.0, -1.0])
def test_the_default_estimator_leaves_the_upper_bound_after_an_effort_glitch(scale):
    # Issue 23 item 6, measured through the node's input rules: 2 s of the effort x3 (or negated) from t = 10 s
    # took the iterated RUKF (the default) to omega_s = 100 with alpha = [-1.39, 1.77, 0.01]: alpha0 + alpha1 fitted
    # as one Coulomb term, a local optimum it held to t = 40 s (x-1: 47 at 40 s). The alphas are kept >= 0 with
    # omega_s estimated, and a challenger restarted off the bound takes over on the data's word.
    trace, estimator = _glitched_loop('irukf', scale, 45.0)
    t, omega_s_hat = trace['t'], trace['omega_s_hat']
    last = omega_s_hat[t >= 40.0]
    alphas = np.stack([trace[f'alpha{i}_hat'] for i in range(3)])
    print(f'x{scale:g}: omega_s_hat max after the glitch {omega_s_hat[t >= 12.0].max():.3g}, over 40-45 s '
          f'{last.min():.3g} .. {last.max():.3g}; trials {estimator.bound_escape.trials}, escapes '
          f'{estimator.bound_escape.escapes}; alpha_hat at 45 s {alphas[:, -1].round(3).tolist()}')
    assert np.all((last > 2.4 / 1.5) & (last < 2.4 * 1.5))
    assert np.all(alphas[:, t >= 12.0] >= -1e-12)


@pytest.mark.parametrize('value', [1e-9, 1e-3, 0.5, -1.0, math.nan])
def test_a_trial_too_short_to_score_is_refused_naming_the_setting(value):
    # A trial is scored over its second half: 1e-9 s started a trial every other sample at a bound (1000 trials in
    # 2000 samples, each a new estimator) that could never be won (no samples scored). 0 (off) or at least 1 s.
    with pytest.raises(ValueError, match='omega_s_escape_trial'):
        FrictionEstimatorConfig(estimate_omega_s=True, omega_s_escape_trial=value)


@pytest.mark.parametrize('value', [0.0, 1.0, 10.0])
def test_off_or_a_trial_of_a_second_or_more_is_accepted(value):
    assert FrictionEstimatorConfig(estimate_omega_s=True, omega_s_escape_trial=value).omega_s_escape_trial == value
