"""Closed loop (short runs): the RUKF learns the friction from a wrong start and beats PD without
compensation; seeds make runs reproducible; metrics on a synthetic trace with known answers."""
import math

import numpy as np
import pytest

from rukf_ros.control.law import ControllerGains
from rukf_ros.experiment.cli import make_config
from rukf_ros.experiment.closed_loop import ClosedLoopConfig, run_closed_loop
from rukf_ros.experiment.metrics import low_velocity_mask, settling_time, summarize
from rukf_ros.experiment.traces import COLUMNS, Trace

TRUE_ALPHA = np.array([0.3, 0.2, 0.02])


@pytest.fixture(scope='module')
def rukf_30s():
    config = make_config('rukf', 4, 2.4, 30.0, seed=3)
    assert np.all(np.abs(np.array(config.estimator.initial_alpha) - TRUE_ALPHA) > 0)   # wrong start
    return config, run_closed_loop(config)


def test_rukf_learns_friction_from_wrong_start(rukf_30s):
    config, trace = rukf_30s
    initial_error = np.abs(np.array(config.estimator.initial_alpha) - TRUE_ALPHA)
    final_error = np.abs(trace.alpha_hat[-500:].mean(axis=0) - TRUE_ALPHA)
    assert np.all(final_error < initial_error / 3), (final_error, initial_error)
    assert np.all(np.isfinite(trace.alpha_hat))


def test_compensation_beats_plain_pd(rukf_30s):
    config, trace = rukf_30s
    plain = run_closed_loop(config.replace(gains=ControllerGains(compensation=False)))
    def rms(tr):
        return np.sqrt(np.mean((tr['theta_ref'] - tr['theta']) ** 2))
    assert rms(trace) < rms(plain)
    assert np.all(plain['compensation'] == 0.0)


def test_trace_columns_and_progress():
    calls = []
    trace = run_closed_loop(make_config('ukf', 1, 2.4, 2.5, seed=0), progress=calls.append)
    assert set(trace.columns) == set(COLUMNS) and len(trace) == 2500
    assert sum(calls) == 2500
    np.testing.assert_allclose(np.diff(trace['t']), 1e-3, rtol=1e-9)
    resolution = 2 * np.pi / 4096
    offset = trace.meta['encoder_grid_offset']
    counts = (trace['angle_measured'] + offset) / resolution
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)          # quantised
    assert np.max(np.abs(trace['angle_measured'] - trace['theta'])) <= resolution / 2 + 1e-12


def test_same_seed_same_trace_other_seed_differs():
    a = run_closed_loop(make_config('rukf', 2, 2.4, 1.5, seed=7))
    b = run_closed_loop(make_config('rukf', 2, 2.4, 1.5, seed=7))
    c = run_closed_loop(make_config('rukf', 2, 2.4, 1.5, seed=8))
    for name in COLUMNS:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert not np.array_equal(a['theta'], c['theta'])


def test_same_seed_same_trace_at_every_length():
    # The encoder grid offset used to be drawn after the disturbance array, so it moved with the duration.
    short = run_closed_loop(make_config('ukf', 1, 2.4, 2.0, seed=5))
    long = run_closed_loop(make_config('ukf', 1, 2.4, 5.0, seed=5))
    assert short.meta['encoder_grid_offset'] == long.meta['encoder_grid_offset']
    n = len(short)
    for name in COLUMNS:
        np.testing.assert_array_equal(short[name], long[name][:n], err_msg=name)


@pytest.mark.parametrize('bad', [dict(duration=-1.0), dict(dt=0.0), dict(plant_substep=2e-3),
                                 dict(true_alpha=(0.3, 0.2)), dict(seed=-1), dict(disturbance_std=float('nan'))])
def test_bad_config(bad):
    with pytest.raises(ValueError):
        ClosedLoopConfig(**bad)


def _synthetic_trace(duration=200.0, dt=0.01):
    """A made-up trace whose metrics are known in closed form."""
    t = np.arange(0.0, duration, dt)
    cols = {name: np.zeros_like(t) for name in COLUMNS}
    cols['t'] = t
    cols['theta_ref'] = np.where(low_velocity_mask(t, 0.01), 0.002, 0.001)    # error 2e-3 slow, 1e-3 fast
    cols['alpha0_hat'] = 0.3 + 0.01 * np.sin(2 * np.pi * t / 50.0)            # 50 s periodic
    cols['alpha1_hat'] = np.where(t < 70.0, 0.5, 0.2)                          # settles at 70 s
    cols['alpha2_hat'] = np.full_like(t, 0.02)
    cols['friction_hat'] = np.full_like(t, 0.05)
    return Trace(cols, {})


def test_metrics_on_synthetic_trace():
    s = summarize(_synthetic_trace(), TRUE_ALPHA, initial_alpha=(0.15, 0.1, 0.01))
    assert s['rms_tracking_low_velocity'] == pytest.approx(2e-3)
    assert s['rms_tracking_high_velocity'] == pytest.approx(1e-3)
    assert s['alpha_rms_error'][0] == pytest.approx(0.01 / np.sqrt(2), rel=1e-3)
    assert s['alpha_rms_error'][2] == pytest.approx(0.0, abs=1e-15)
    assert s['alpha_std_last_period'][0] == pytest.approx(0.01 / np.sqrt(2), rel=1e-3)
    assert s['alpha_period_repeatability'][0] == pytest.approx(0.0, abs=1e-9)
    assert s['alpha_settling_time'][1] == pytest.approx(70.0, abs=0.011)
    assert s['alpha_settling_time'][0] == 0.0          # a periodic pattern from the start is settled
    assert s['friction_rms_error'] == pytest.approx(0.05)
    assert s['alpha_initial_error'] == pytest.approx([0.15, 0.1, 0.01])


def test_settling_time_edge_cases():
    t = np.linspace(0, 300, 30001)
    step = np.where(t < 40.0, 1.0, 0.3)
    assert settling_time(t, step, band=0.01) == pytest.approx(40.0)       # settles at the step
    assert settling_time(t, np.ones_like(t), band=0.01) == 0.0           # never leaves the band
    assert np.isnan(settling_time(t[:5001], step[:5001], band=0.01))     # 50 s: too short to judge
    late = np.where(t < 250.0, 1.0, 0.3)                                  # in the band for 50 s only
    assert settling_time(t, late, band=0.01) == math.inf


def test_wandering_estimate_never_settles():
    # The old rule (the range over the last 100 s as the band) called a random walk settled within seconds.
    t = np.arange(0.0, 400.0, 1e-3)
    rng = np.random.default_rng(1)
    for _ in range(5):
        walk = 0.2 + np.cumsum(rng.normal(0.0, 2e-4, t.size))    # std 0.2 N m after 1000 s, 0.06 after 100 s
        assert settling_time(t, walk, band=0.02) == math.inf
    cols = {name: np.zeros_like(t) for name in COLUMNS}
    cols['t'] = t
    cols['alpha1_hat'] = 0.2 + np.cumsum(rng.normal(0.0, 2e-4, t.size))
    assert summarize(Trace(cols, {}), TRUE_ALPHA)['alpha_settling_time'][1] == math.inf


def test_jitter_sees_sample_to_sample_alternation():
    trace = _synthetic_trace()
    smooth = summarize(trace, TRUE_ALPHA)['alpha_jitter_last_period']
    assert smooth[2] == 0.0
    assert smooth[0] == pytest.approx(0.01 * 2 * np.pi / 50 * 0.01 / np.sqrt(2), rel=1e-2)
    alternating = (np.arange(len(trace)) % 2) * 0.3                   # 0, 0.3, 0, 0.3, ...
    trace.columns['alpha1_hat'] = 0.2 + alternating
    assert summarize(trace, TRUE_ALPHA)['alpha_jitter_last_period'][1] == pytest.approx(0.3)
