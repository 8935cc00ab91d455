"""The iterated window UKF keeps the filters' contract: input checks (ValueError naming the argument, state
unchanged), batch filtering, reset, runtime noise changes that keep the state, and repairs instead of NaN."""
import numpy as np
import pytest

from rukf_ros.estimation import IteratedWindowUKF, RecedingHorizonUKF, UnscentedKalmanFilter

A = np.array([[1.0, 0.1], [-0.2, 0.9]])


def fx(X, u):
    return A @ X + np.vstack([0.05 * np.sin(X[1]), np.zeros(X.shape[1])]) + (0.0 if u is None else u)


COMMON = dict(fx=fx, measurement_matrix=[[1.0, 0.0]], Q=np.diag([1e-3, 1e-2]), R=[[1e-2]], x0=[0.0, 0.5],
              P0=np.eye(2))


def data(steps=15, seed=0):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((steps, 1)), [float(v) for v in rng.standard_normal(steps)]


def snapshot(filt):
    window = filt.window()
    return (filt.mean.copy(), filt.cov.copy(), window.means.copy(), window.cov.copy(), filt.last_nis,
            filt.repair_count)


def assert_same(a, b):
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize('kwargs,name', [
    (dict(horizon=0), 'horizon'), (dict(horizon=2.5), 'horizon'), (dict(iterations=0), 'iterations'),
    (dict(iterations=True), 'iterations'), (dict(iterations=1.5), 'iterations'),
    (dict(input_batch='yes'), 'input_batch'), (dict(P0=-np.eye(2)), 'P0'), (dict(Q=np.eye(3)), 'Q'),
])
def test_bad_construction_is_rejected_naming_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=name):
        IteratedWindowUKF(**{**COMMON, **kwargs})


def test_bad_steps_are_rejected_and_leave_the_state_unchanged():
    ys, us = data()
    filt = IteratedWindowUKF(horizon=3, iterations=3, **COMMON)
    for k in range(6):
        filt.step(ys[k], us[k])
    before = snapshot(filt)
    for args, name in (((np.array([np.nan]), 0.1), 'y'), ((np.zeros(2), 0.1), 'y'), ((ys[6], float('inf')), 'u'),
                       ((ys[6], 0.1, np.eye(3)), 'Q'), ((ys[6], 0.1, np.full((2, 2), np.nan)), 'Q')):
        with pytest.raises(ValueError, match=name):
            filt.step(*args)
        assert_same(snapshot(filt), before)


def test_model_failure_in_a_later_pass_leaves_the_state_unchanged():
    """fx fails only on the window's relinearisation (after the step's first call): the step is rejected whole."""
    armed = []

    def fragile(X, u):
        if armed:
            armed.append(X.shape[1])
            if len(armed) > 2:
                return X * np.nan
        return fx(X, u)

    ys, us = data()
    filt = IteratedWindowUKF(**{**COMMON, 'fx': fragile}, horizon=3, iterations=2)
    for k in range(8):
        filt.step(ys[k], us[k])
    before = snapshot(filt)
    armed.append(0)
    with pytest.raises(ValueError, match='fx returned NaN'):
        filt.step(ys[8], us[8])
    assert armed[1:] == [5, 5]      # the new transition's call went through; the window's failed
    assert_same(snapshot(filt), before)


def test_nis_gate_rejects_an_outlier_and_keeps_the_state():
    ys, us = data()
    filt = IteratedWindowUKF(horizon=3, iterations=2, nis_gate=1e4, **COMMON)
    for k in range(5):
        filt.step(ys[k], us[k])
    before = snapshot(filt)
    with pytest.raises(ValueError, match='outlier'):
        filt.step(np.array([1e4]), us[5])
    assert_same(snapshot(filt), before)
    filt.step(ys[5], us[5])       # and carries on


def test_filter_reset_and_window_before_any_step():
    ys, us = data(20)
    filt = IteratedWindowUKF(horizon=4, iterations=2, **COMMON)
    assert filt.window().means.shape == (0, 2) and filt.window().cov.shape == (0, 0)
    result = filt.filter(ys, us)
    filt.reset()
    assert filt.window().means.shape == (0, 2)
    np.testing.assert_array_equal(filt.mean, COMMON['x0'])
    for k in range(20):
        est = filt.step(ys[k], us[k])
        np.testing.assert_array_equal(result.means[k], est.mean)
        np.testing.assert_array_equal(result.covs[k], est.cov)


def test_set_noise_keeps_the_state_and_applies_from_the_next_step():
    """After set_noise the filter continues from its full state; with a new Q that is exactly a twin fed that
    Q per step. The paper's RUKF and the UKF take the same call."""
    ys, us = data(20)
    Q2, R2 = np.diag([5e-3, 3e-2]), np.array([[4e-2]])
    for cls, extra in ((IteratedWindowUKF, dict(horizon=4, iterations=2)), (RecedingHorizonUKF, dict(horizon=4)),
                       (UnscentedKalmanFilter, {})):
        a, b = cls(**COMMON, **extra), cls(**COMMON, **extra)
        for k in range(10):
            a.step(ys[k], us[k])
            b.step(ys[k], us[k])
        before = (a.mean.copy(), a.cov.copy())
        a.set_noise(Q=Q2)
        np.testing.assert_array_equal(a.mean, before[0])
        np.testing.assert_array_equal(a.cov, before[1])
        for k in range(10, 20):
            np.testing.assert_allclose(a.step(ys[k], us[k]).mean, b.step(ys[k], us[k], Q2).mean, rtol=0, atol=1e-14)
        # R: the same as a filter built with R2 when changed before the first step.
        fresh, changed = cls(**{**COMMON, 'R': R2}, **extra), cls(**COMMON, **extra)
        changed.set_noise(R=R2)
        for k in range(10):
            np.testing.assert_allclose(changed.step(ys[k], us[k]).mean, fresh.step(ys[k], us[k]).mean,
                                       rtol=0, atol=1e-14)
        with pytest.raises(ValueError, match='R'):
            changed.set_noise(R=[[-1.0]])


def test_collapsed_covariance_is_repaired_and_counted_never_nan():
    """A model that maps everything to one point with Q = 0 leaves zero covariances: the factorisations
    are repaired (and counted), the estimates stay finite."""
    def collapse(X, u):
        return np.zeros_like(X) + np.array([[0.3], [0.1]])

    filt = IteratedWindowUKF(fx=collapse, hx=lambda X: X[:1] ** 2, Q=np.zeros((2, 2)), R=[[1e-2]], x0=[0.0, 0.0],
                             P0=np.eye(2), horizon=3, iterations=3)
    ys, _ = data(8)
    for k in range(8):
        est = filt.step(ys[k])
        assert np.isfinite(est.mean).all() and np.isfinite(est.cov).all()
    assert filt.repair_count > 0
    assert np.isfinite(filt.window().cov).all()


@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
@pytest.mark.parametrize('how', ['deepcopy', 'pickle'])
def test_a_copied_filter_continues_exactly_as_the_original(estimator, how):
    # The window filters keep work matrices with views into them; numpy copies a view as an array of its own,
    # so a plain deep copy (or a pickle round trip, e.g. to a worker process) used to step differently from the
    # original (by 1e-3 rad in theta after 40 samples).
    import copy
    import pickle

    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
    original = FrictionEstimator(FrictionEstimatorConfig(estimator=estimator))
    for k in range(20):
        original.step(k * 1e-3, 1e-4 * k * k, 0.3)
    clone = copy.deepcopy(original) if how == 'deepcopy' else pickle.loads(pickle.dumps(original))
    for k in range(20, 60):
        a, b = original.step(k * 1e-3, 1e-4 * k * k, 0.3), clone.step(k * 1e-3, 1e-4 * k * k, 0.3)
        assert (a.theta, a.omega, *a.alpha) == (b.theta, b.omega, *b.alpha), k
