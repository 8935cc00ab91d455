"""The UKF against an independent implementation (filterpy), and the RUKF with h = 1 against the UKF."""
import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints as FilterpyPoints
from filterpy.kalman import UnscentedKalmanFilter as FilterpyUKF

from rukf_ros.estimation import RecedingHorizonUKF, UnscentedKalmanFilter

DT = 0.01


def pendulum_fx(X, u):
    """Damped pendulum with a torque input and a slowly drifting bias: X (3, m) -> (3, m)."""
    angle, rate, bias = X
    out = np.empty_like(X)
    out[0] = angle + DT * rate
    out[1] = rate + DT * (-9.81 * np.sin(angle) - 0.3 * rate * np.abs(rate) + u + bias)
    out[2] = bias
    return out


def range_bearing_hx(X):
    """Nonlinear measurements of the pendulum tip: X (3, m) -> (2, m)."""
    return np.vstack([np.sin(X[0]) + 0.1 * X[1] ** 2, np.cos(X[0]) * (1.0 + 0.2 * X[2])])


Q = np.diag([1e-5, 1e-3, 1e-4])
R = np.array([[1e-3, 2e-4], [2e-4, 2e-3]])
X0 = np.array([0.8, 0.0, 0.1])
P0 = np.diag([0.2, 0.5, 0.3])


def simulate(steps, seed=0):
    rng = np.random.default_rng(seed)
    us = 2.0 * np.sin(0.7 * np.arange(steps) * DT * 10)
    x = np.array([1.0, 0.3, 0.0])
    ys = np.empty((steps, 2))
    for k in range(steps):
        x = pendulum_fx(x[:, None], us[k])[:, 0] + np.sqrt(np.diag(Q)) * rng.standard_normal(3)
        ys[k] = range_bearing_hx(x[:, None])[:, 0] + np.linalg.cholesky(R) @ rng.standard_normal(2)
    return ys, us


def filterpy_run(ys, us, alpha, beta, kappa):
    points = FilterpyPoints(3, alpha=alpha, beta=beta, kappa=kappa)
    ukf = FilterpyUKF(dim_x=3, dim_z=2, dt=DT, points=points,
                      fx=lambda x, dt, u: pendulum_fx(x[:, None], u)[:, 0],
                      hx=lambda x: range_bearing_hx(x[:, None])[:, 0])
    ukf.x, ukf.P, ukf.Q, ukf.R = X0.copy(), P0.copy(), Q.copy(), R.copy()
    means, covs, innovations = [], [], []
    for y, u in zip(ys, us):
        ukf.predict(u=u)
        ukf.update(y)
        means.append(ukf.x.copy())
        covs.append(ukf.P.copy())
        innovations.append(ukf.y.copy())
    return np.array(means), np.array(covs), np.array(innovations)


# alpha = 1e-3 puts weights of order 1/alpha^2 = 1e6 on cancelling terms: both implementations lose about
# six digits there, so the agreement is looser (it is still ~1e-9 where a wrong formula is off by ~1e-2).
@pytest.mark.parametrize('alpha,beta,kappa,atol_mean,atol_cov', [
    (1.0, 2.0, 0.0, 1e-11, 1e-13), (0.5, 2.0, 0.0, 1e-11, 1e-13),
    (1e-3, 2.0, 0.0, 1e-8, 1e-9), (1.0, 0.0, 1.0, 1e-11, 1e-13)])
def test_ukf_matches_filterpy_on_a_nonlinear_model(alpha, beta, kappa, atol_mean, atol_cov):
    ys, us = simulate(300)
    want_m, want_P, want_e = filterpy_run(ys, us, alpha, beta, kappa)
    ukf = UnscentedKalmanFilter(fx=pendulum_fx, hx=range_bearing_hx, Q=Q, R=R, x0=X0, P0=P0,
                                alpha=alpha, beta=beta, kappa=kappa)
    for k in range(len(ys)):
        est = ukf.step(ys[k], us[k])
        np.testing.assert_allclose(est.mean, want_m[k], rtol=0, atol=atol_mean, err_msg=f'mean, step {k}')
        np.testing.assert_allclose(est.cov, want_P[k], rtol=0, atol=atol_cov, err_msg=f'cov, step {k}')
        np.testing.assert_allclose(ukf.last_innovation, want_e[k], rtol=0, atol=atol_mean)
    # The run is genuinely nonlinear: the angle swings far outside the small-angle (linear) range.
    assert np.abs(want_m[:, 0]).max() > 0.5


def test_rukf_with_horizon_one_is_the_ukf_step_by_step():
    ys, us = simulate(400, seed=1)
    kw = dict(fx=pendulum_fx, hx=range_bearing_hx, Q=Q, R=R, x0=X0, P0=P0, alpha=0.7, beta=2.0, kappa=0.5,
              dQ=np.diag([0.0, 1e-4, 0.0]))
    ukf = UnscentedKalmanFilter(**kw)
    rukf = RecedingHorizonUKF(horizon=1, **kw)
    for k in range(len(ys)):
        a = ukf.step(ys[k], us[k])
        b = rukf.step(ys[k], us[k])
        np.testing.assert_allclose(b.mean, a.mean, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(b.cov, a.cov, rtol=1e-11, atol=1e-14)
        assert rukf.last_nis == pytest.approx(ukf.last_nis, rel=1e-10)
        np.testing.assert_allclose(rukf.last_innovation, ukf.last_innovation, rtol=1e-12, atol=1e-13)
        window = rukf.window()
        np.testing.assert_allclose(window.means[0], a.mean, rtol=1e-12, atol=1e-13)


def test_longer_horizon_differs_from_the_ukf_on_a_nonlinear_model():
    """The h = 1 test above would pass for a RUKF that ignored its horizon; this one would not."""
    ys, us = simulate(200, seed=2)
    kw = dict(fx=pendulum_fx, hx=range_bearing_hx, Q=Q, R=R, x0=X0, P0=P0)
    a = UnscentedKalmanFilter(**kw).filter(ys, us)
    b = RecedingHorizonUKF(horizon=5, **kw).filter(ys, us)
    assert np.isfinite(b.means).all() and np.isfinite(b.covs).all()
    assert np.abs(a.means - b.means).max() > 1e-6


def test_batch_filter_equals_stepping():
    ys, us = simulate(50, seed=3)
    Qs = np.array([Q * (1 + 0.5 * np.sin(k)) for k in range(len(ys))])
    for cls, extra in ((UnscentedKalmanFilter, {}), (RecedingHorizonUKF, {'horizon': 3})):
        kw = dict(fx=pendulum_fx, hx=range_bearing_hx, Q=Q, R=R, x0=X0, P0=P0, **extra)
        batch = cls(**kw).filter(ys, us, Qs)
        stepper = cls(**kw)
        for k in range(len(ys)):
            est = stepper.step(ys[k], us[k], Qs[k])
            np.testing.assert_array_equal(batch.means[k], est.mean)
            np.testing.assert_array_equal(batch.covs[k], est.cov)


def test_per_step_q_overrides_the_constructor_q_for_that_step_only():
    ys, us = simulate(30, seed=4)
    big = Q * 10.0
    for cls, extra in ((UnscentedKalmanFilter, {}), (RecedingHorizonUKF, {'horizon': 4})):
        kw = dict(fx=pendulum_fx, hx=range_bearing_hx, R=R, x0=X0, P0=P0, **extra)
        overridden = cls(Q=Q, **kw)
        constructed = cls(Q=big, **kw)
        for k in range(len(ys)):
            a = overridden.step(ys[k], us[k], Q=big)
            b = constructed.step(ys[k], us[k])
            np.testing.assert_allclose(a.mean, b.mean, rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(a.cov, b.cov, rtol=1e-12, atol=1e-16)
        # ...and without the override the constructor's Q is used again.
        c = overridden.step(ys[0], us[0])
        d = constructed.step(ys[0], us[0])
        assert not np.allclose(c.cov, d.cov, rtol=1e-6, atol=0)


def test_reset_restarts_the_filter():
    ys, us = simulate(40, seed=5)
    for cls, extra in ((UnscentedKalmanFilter, {}), (RecedingHorizonUKF, {'horizon': 4})):
        filt = cls(fx=pendulum_fx, hx=range_bearing_hx, Q=Q, R=R, x0=X0, P0=P0, **extra)
        first = filt.filter(ys, us)
        filt.reset()
        np.testing.assert_array_equal(filt.mean, X0)
        np.testing.assert_array_equal(filt.cov, P0)
        again = filt.filter(ys, us)
        np.testing.assert_array_equal(first.means, again.means)
        filt.reset(x0=np.zeros(3), P0=np.eye(3))
        np.testing.assert_array_equal(filt.mean, np.zeros(3))
        if cls is RecedingHorizonUKF:
            assert filt.window().means.shape == (0, 3)


def test_estimates_are_read_only_views():
    filt = UnscentedKalmanFilter(fx=pendulum_fx, hx=range_bearing_hx, Q=Q, R=R, x0=X0, P0=P0)
    est = filt.step(np.array([0.5, 0.7]), 0.0)
    with pytest.raises(ValueError):
        est.mean[0] = 1.0
    np.testing.assert_allclose(est.std, np.sqrt(np.diag(est.cov)))


def test_rukf_keeps_its_own_copy_of_array_inputs():
    """The window re-runs its inputs every step: a caller reusing one input buffer must not corrupt it."""
    ys, us = simulate(30, seed=6)

    def fx_array(X, u):
        return pendulum_fx(X, u[0])
    kw = dict(fx=fx_array, hx=range_bearing_hx, Q=Q, R=R, x0=X0, P0=P0, horizon=5)
    fresh, reused = RecedingHorizonUKF(**kw), RecedingHorizonUKF(**kw)
    buffer = np.zeros(1)
    for k in range(len(ys)):
        buffer[0] = us[k]
        a = fresh.step(ys[k], np.array([us[k]]))
        b = reused.step(ys[k], buffer)
        np.testing.assert_array_equal(a.mean, b.mean)
