"""The variance floor of an estimated parameter (rukf_ros/motor_estimator/parameter_memory.py): where the data stop
informing it, its variance returns to the prior's within the memory, so that the estimate cannot be held where
the data say nothing about it (issue 23 item 6); while the data inform it, nothing changes."""
import math

import numpy as np

from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.parameter_memory import ParameterMemory, clipped_variances

DT = 1e-3
Q_WALK = 1e-6          # per step, the random walk of the parameter


def _scalar_filter(memory, steps, information_per_step, variance=1.0):
    """A scalar random-walk parameter measured with the given information per step (0: the data say nothing),
    its process noise taken from the memory: the variances after each step."""
    out = []
    for k in range(steps):
        Q = memory.process_noise(np.array([[Q_WALK]]))
        predicted = variance + Q[0, 0]
        variance = 1.0 / (1.0 / predicted + information_per_step(k))
        memory.record(k * DT, np.array([[variance]]))
        out.append(variance)
    return np.array(out)


def test_without_information_the_variance_returns_to_the_prior_within_the_memory():
    prior = 4.0
    memory = ParameterMemory([0], memory=1.0, prior_variances=[prior])
    # 2 s of informative data (the variance falls to ~1e-3), then 3 s where the data say nothing
    variances = _scalar_filter(memory, 5000, lambda k: 1.0 if k < 2000 else 0.0, variance=prior)
    informed, plateau_start, plateau_end = variances[1999], variances[2500], variances[-1]
    print(f'variance informed {informed:.3g}, 0.5 s without information {plateau_start:.3g}, '
          f'3 s without {plateau_end:.3g} (prior {prior})')
    assert informed < 1e-2
    assert plateau_start < 1e-2                       # within the memory: what the data gave is kept
    assert plateau_end > 0.9 * prior                  # after it: back to the prior


def test_while_the_data_inform_the_parameter_nothing_is_raised():
    memory = ParameterMemory([0], memory=1.0, prior_variances=[4.0])
    variances = _scalar_filter(memory, 5000, lambda k: 1.0, variance=4.0)
    free = _scalar_filter(ParameterMemory([0], memory=1e9, prior_variances=[4.0]), 5000, lambda k: 1.0, variance=4.0)
    assert memory.raised_steps == 0
    np.testing.assert_array_equal(variances, free)


def test_clipped_sigma_points_do_not_compound():
    # A UKF holding its mean at a bound clips half its sigma points every step: without the memory the variance
    # falls by the same factor each step (the collapse at a bound); with it, once the memory is full, it stays.
    config = FrictionEstimatorConfig(estimator='ukf', estimate_omega_s=True)
    points = FrictionEstimator(config).filter._points
    lower = np.array([-np.inf] * 5 + [math.log(1e-3)])
    upper = np.array([np.inf] * 5 + [math.log(1e2)])
    mean = np.array([0.0, 0.0, 0.3, 0.2, 0.02, lower[5]])
    cov = np.diag([1e-4, 1e-2, 1e-2, 1e-2, 1e-4, 4.0])
    clipped = clipped_variances(mean, cov, points, lower, upper, [5])
    ratio = clipped[0] / 4.0
    print(f'one clipped step keeps {ratio:.3f} of the variance')
    assert 0.2 < ratio < 0.8
    assert clipped_variances(np.append(mean[:5], 0.0), np.diag([1e-4, 1e-2, 1e-2, 1e-2, 1e-4, 0.01]), points,
                             lower, upper, [5]) is None     # no sigma point reaches a bound: the filter's own

    memory = ParameterMemory([0], memory=0.01, prior_variances=[4.0])
    variance = 4.0
    for k in range(200):
        start = np.array([ratio * variance])           # the filter's clipped prediction, no information
        Q = memory.process_noise(np.array([[Q_WALK]]), start)
        variance = start[0] + Q[0, 0]
        memory.record(k * DT, np.array([[variance]]))
    print(f'after 200 clipped steps without information: variance {variance:.3g} (uncorrected {ratio ** 200:.1e})')
    assert variance > ratio * 4.0 * 0.99


def test_both_backends_raise_the_same_process_noise():
    # The floor is applied outside the kernels (a per-step Q), so the compiled and the reference paths raise the
    # same steps and give the same numbers while it acts: a 0.05 s memory makes it act on a 1 s stream. (On a
    # stream with the effort negated the window filters are ill-conditioned while it acts: a 1e-13 change of one
    # angle moves the reference path's own estimate by ~2, so the two paths are compared where they are not.)
    # Measured: ukf 5e-11, irukf 9e-13, rukf 1.9e-9 (its interleaved chains add their rounding up).
    from rukf_ros.control.reference import PaperReference
    from rukf_ros.experiment.cli import make_config
    from rukf_ros.experiment.closed_loop import run_closed_loop
    trace = run_closed_loop(make_config('ukf', omega_s=2.4, duration=1.0, seed=1).replace(
        reference=PaperReference(envelope_hz=0.2)))
    stamps, angles = trace['t'], trace['angle_measured']
    torques = np.concatenate([[0.0], trace['torque'][:-1]])
    for estimator, tolerance in (('ukf', 1e-10), ('irukf', 1e-10), ('rukf', 1e-8)):
        rows, raised = [], []
        for backend in ('reference', 'compiled'):
            est = FrictionEstimator(FrictionEstimatorConfig(estimator=estimator, backend=backend,
                                                            estimate_omega_s=True, log_omega_s_memory=0.05))
            rows.append(est.run(stamps, angles, torques))
            raised.append(est.omega_s_memory.raised_steps)
        print(f'{estimator}: floor raised on {raised} steps, max |compiled - reference| '
              f'{np.max(np.abs(rows[1] - rows[0])):.1e}')
        assert raised[0] == raised[1] > 0
        np.testing.assert_allclose(rows[1], rows[0], rtol=tolerance, atol=tolerance)


def _scalar_filter_with_mean(memory, steps, information_per_step, value, variance, mean):
    """:func:`_scalar_filter` with the mean: each informative step measures ``value``; the memory's mean moves
    are applied as the estimator applies them (a restart from the moved mean). The means after each step."""
    out = []
    for k in range(steps):
        Q = memory.process_noise(np.array([[Q_WALK]]))
        moved = memory.shift(np.array([mean]), np.array([[variance]]))
        if moved is not None:
            mean = moved[0]
        predicted = variance + Q[0, 0]
        information = information_per_step(k)
        variance = 1.0 / (1.0 / predicted + information)
        mean = mean + variance * information * (value - mean)
        memory.record(k * DT, np.array([[variance]]))
        out.append(mean)
    return np.array(out)


def test_without_information_the_mean_returns_to_the_prior_too():
    # Issue 23 item 6: a glitch drove alpha1 to -3..-5 N m, where omega_s at its bound hides it from the data; the
    # variance floor alone gave it back its prior's variance but left it there (no data move it). The information
    # forgotten is the data's: with it goes the data's pull on the mean, which returns to the prior's.
    prior_mean, prior = 0.0, 4.0
    memory = ParameterMemory([0], memory=1.0, prior_variances=[prior], prior_means=[prior_mean])
    means = _scalar_filter_with_mean(memory, 5000, lambda k: 1.0 if k < 2000 else 0.0, value=5.0,
                                     variance=prior, mean=prior_mean)
    print(f'mean informed {means[1999]:.4g}, 0.5 s without information {means[2500]:.4g}, 3 s without '
          f'{means[-1]:.4g} (prior {prior_mean}, data 5); {memory.shifts} moves')
    assert abs(means[1999] - 5.0) < 0.05
    assert abs(means[2500] - 5.0) < 0.05              # within the memory: what the data said is kept
    assert abs(means[-1] - prior_mean) < 0.1 * math.sqrt(prior)   # after it: the prior's mean


def test_while_the_data_inform_the_parameter_the_mean_is_not_moved():
    memory = ParameterMemory([0], memory=1.0, prior_variances=[4.0], prior_means=[0.0])
    means = _scalar_filter_with_mean(memory, 5000, lambda k: 1.0, value=5.0, variance=4.0, mean=0.0)
    free = _scalar_filter_with_mean(ParameterMemory([0], memory=1.0, prior_variances=[4.0]), 5000, lambda k: 1.0,
                                    value=5.0, variance=4.0, mean=0.0)
    assert memory.shifts == 0
    np.testing.assert_array_equal(means, free)
