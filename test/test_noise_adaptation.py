"""The friction parameters' process noise matched to the innovations (motor_estimator/noise_adaptation.py): the law
against its closed form, the Q it gives, and the estimator with it -- raised under a wrong friction basis, left at
the configured noise under the right one, the same numbers on both backends."""
import math

import numpy as np
import pytest

from rukf_ros.experiment.cli import main, make_config, run_command
from rukf_ros.experiment.closed_loop import run_closed_loop, run_label
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.noise_adaptation import (
    LOG_STEP,
    MEAN_SPEEDUP,
    NIS_CAP,
    InnovationMatchedScale,
    alpha_noise_adaptation,
)

DT = 1e-3


def _feed(scale, nis, seconds):
    for _ in range(int(round(seconds / DT))):
        scale.update(nis, DT)
    return scale


def test_consistent_innovations_keep_the_configured_noise():
    scale = _feed(InnovationMatchedScale([2, 3, 4], 10.0, 1000.0), 1.0, 30.0)
    assert scale.scale == 1.0 and scale.log_scale == 0.0
    # Innovations smaller than predicted never take the noise below the configured one.
    assert _feed(scale, 0.5, 30.0).scale == 1.0


def test_large_innovations_raise_the_noise_at_the_rate_of_the_law():
    tau, nis, seconds = 10.0, 2.0, 20.0
    scale = _feed(InnovationMatchedScale([2, 3, 4], tau, 1000.0), nis, seconds)
    # Closed form of the law for a constant NIS: the mean approaches it exponentially (rate MEAN_SPEEDUP / tau,
    # in steps of dt), and log lambda integrates log(mean) / tau.
    rate = DT * MEAN_SPEEDUP / tau
    means = nis + (1.0 - nis) * (1.0 - rate) ** np.arange(1, int(seconds / DT) + 1)
    expected = float(np.sum(np.log(means)) * DT / tau)
    assert scale.log_scale == pytest.approx(expected, rel=1e-9)
    assert scale.scale == pytest.approx(math.exp(round(expected / LOG_STEP) * LOG_STEP), rel=1e-12)
    # ... back to the configured noise once the innovations are consistent again, never below it.
    _feed(scale, 0.8, 200.0)
    assert scale.scale == 1.0


def test_the_scale_is_bounded_and_an_outlier_moves_it_only_so_far():
    scale = _feed(InnovationMatchedScale([2, 3, 4], 1.0, 5.0), NIS_CAP, 30.0)
    assert scale.scale == pytest.approx(5.0, rel=LOG_STEP)
    fresh = InnovationMatchedScale([2, 3, 4], 10.0, 1000.0)
    fresh.update(1e12, DT)          # one glitch: counted as NIS_CAP
    assert fresh.nis_mean == pytest.approx(1.0 + DT * MEAN_SPEEDUP / 10.0 * (NIS_CAP - 1.0))
    for value in (math.nan, math.inf):      # a first or rejected step has no NIS
        before = (fresh.nis_mean, fresh.log_scale)
        fresh.update(value, DT)
        assert (fresh.nis_mean, fresh.log_scale) == before


def test_apply_scales_the_block_only_and_keeps_one_q_while_the_scale_holds():
    scale = InnovationMatchedScale([2, 3, 4], 10.0, 1000.0)
    Q = np.diag([1e-11, 1e-5, 1e-7, 1e-7, 1e-9])
    Q[0, 1] = Q[1, 0] = 1e-9
    assert scale.apply(Q) is Q                        # at scale 1: the filter's own Q, no copy
    _feed(scale, 3.0, 10.0)
    factor = scale.scale
    assert factor > 2.0
    scaled = scale.apply(Q)
    expected = Q.copy()
    expected[2:5, 2:5] *= factor
    np.testing.assert_allclose(scaled, expected, rtol=1e-12, atol=0)
    assert not scaled.flags.writeable
    assert scale.apply(Q) is scaled                   # the same object: the filter checks it once
    scale.reset()
    assert scale.scale == 1.0 and scale.apply(Q) is Q


@pytest.mark.parametrize('kwargs, field', [(dict(alpha_noise_adaptation=-1.0), 'alpha_noise_adaptation'),
                                           (dict(alpha_noise_adaptation=math.nan), 'alpha_noise_adaptation'),
                                           (dict(alpha_noise_max_scale=0.5), 'alpha_noise_max_scale')])
def test_bad_settings_are_refused_by_name(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FrictionEstimatorConfig(**kwargs)
    assert alpha_noise_adaptation(0.0, 1000.0) is None


@pytest.fixture(scope='module')
def loop_inputs():
    """Stamps, measured angles and applied torques (T,) of 4 s of the experiment's closed loop, biased basis."""
    columns = run_closed_loop(make_config('irukf', 4, 0.01, 4.0, seed=3)).columns
    return columns['t'], columns['angle_measured'], np.concatenate([[0.0], columns['torque'][:-1]])


def _run(config, inputs):
    estimator = FrictionEstimator(config)
    return estimator.run(*inputs), estimator


@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
def test_both_backends_give_the_same_numbers_with_the_adaptation(estimator, loop_inputs):
    settings = dict(estimator=estimator, omega_s=0.01, alpha_noise_adaptation=1.0)
    compiled, est_c = _run(FrictionEstimatorConfig(backend='compiled', **settings), loop_inputs)
    reference, est_r = _run(FrictionEstimatorConfig(backend='reference', **settings), loop_inputs)
    assert est_r.alpha_noise_adaptation.scale > 1.0            # the adaptation acted in this run
    assert est_c.alpha_noise_adaptation.scale == pytest.approx(est_r.alpha_noise_adaptation.scale, rel=1e-9)
    np.testing.assert_allclose(compiled, reference, rtol=1e-9, atol=1e-12)


def test_off_is_the_estimator_without_it(loop_inputs):
    plain, _ = _run(FrictionEstimatorConfig(omega_s=0.01), loop_inputs)
    off, est = _run(FrictionEstimatorConfig(omega_s=0.01, alpha_noise_adaptation=0.0), loop_inputs)
    assert est.alpha_noise_adaptation is None
    np.testing.assert_array_equal(plain, off)


def test_a_wrong_basis_raises_the_noise_and_the_right_one_does_not():
    """The closed loop of the experiment, 20 s, one seed: the innovations say the parameters lag only where the
    basis is wrong (biased omega_s 0.01 against a true 2.4). The loop's estimator is replayed on the loop's own
    inputs (the angle measured and the torque commanded one sample before) to read its scale."""
    final = {}
    for omega_s in (2.4, 0.01):
        config = make_config('irukf', 4, omega_s, 20.0, seed=5, alpha_noise_adaptation=10.0)
        columns = run_closed_loop(config).columns
        torque_applied = np.concatenate([[0.0], columns['torque'][:-1]])
        estimator = FrictionEstimator(config.estimator)
        rows = estimator.run(columns['t'], columns['angle_measured'], torque_applied)
        np.testing.assert_array_equal(rows[:, 7], columns['alpha1_hat'])     # the loop's estimator, replayed
        final[omega_s] = estimator.alpha_noise_adaptation
    assert final[0.01].scale > 1.5 and final[0.01].nis_mean > 1.1
    assert final[2.4].scale < 1.2


def test_the_experiment_names_and_reruns_an_adapted_run(tmp_path, capsys):
    config = make_config('irukf', 4, 0.01, 2.0, seed=1, alpha_noise_adaptation=10.0)
    assert run_label(config) == 'irukf_h4_M2_ws0.01_ad10_seed1'
    command = run_command(config)
    assert '--alpha-noise-adaptation 10.0' in command
    assert main(command.split()[1:] + ['--output', str(tmp_path), '--no-progress']) == 0
    assert (tmp_path / 'irukf_h4_M2_ws0.01_ad10_seed1.json').exists()
    with pytest.raises(SystemExit) as refused:
        main(['run', '--alpha-noise-adaptation', '-1', '--output', str(tmp_path)])
    assert refused.value.code == 2
    assert 'alpha-noise-adaptation' in capsys.readouterr().err
