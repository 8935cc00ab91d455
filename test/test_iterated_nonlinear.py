"""The iterated window UKF on nonlinear models: M = 1 is the UKF, an independent plain-loop implementation of
the same iteration agrees, and the published estimates are one recursion (unlike the paper's RUKF)."""
import math

import numpy as np
import pytest

from rukf_ros.estimation import IteratedWindowUKF, RecedingHorizonUKF, UnscentedKalmanFilter

TOL = 1e-9


# ---- M = 1 is the UKF ------------------------------------------------------------------------------------
def pendulum_fx(X, u):
    """A damped pendulum with a drifting gain, vectorised: X (3, m), u torque float."""
    theta, omega, gain = X
    dt = 0.05
    return np.vstack([theta + dt * omega, omega + dt * (-9.0 * np.sin(theta) - 0.3 * omega + gain * u), gain])


def pendulum_hx(X):
    return np.vstack([np.sin(X[0]), X[0] * X[1]])


def pendulum_data(steps, seed):
    rng = np.random.default_rng(seed)
    us = [float(v) for v in 2.0 * np.sin(0.3 * np.arange(steps)) + 0.2 * rng.standard_normal(steps)]
    x = np.array([0.5, 0.0, 1.2])
    ys = []
    for u in us:
        x = pendulum_fx(x[:, None], u)[:, 0] + 0.01 * rng.standard_normal(3)
        ys.append(pendulum_hx(x[:, None])[:, 0] + 0.05 * rng.standard_normal(2))
    Qs = [np.diag([1e-4, 1e-3, 1e-4]) * (1.0 + 0.5 * math.sin(k)) for k in range(steps)]
    return us, np.array(ys), Qs


@pytest.mark.parametrize('h', range(1, 9))
@pytest.mark.parametrize('measurement', ['hx', 'matrix'])
def test_one_pass_publishes_the_ukf_estimates_for_every_horizon(h, measurement):
    us, ys, Qs = pendulum_data(40, h)
    if measurement == 'hx':
        kw = dict(hx=pendulum_hx, R=np.diag([0.05 ** 2, 0.05 ** 2]))
    else:
        kw = dict(measurement_matrix=np.array([[1.0, 0.0, 0.0]]), R=np.array([[0.01]]))
        ys = ys[:, :1]
    common = dict(fx=pendulum_fx, Q=Qs[0], x0=np.array([0.3, 0.1, 1.0]), P0=np.diag([0.1, 0.1, 0.2]), **kw)
    ukf = UnscentedKalmanFilter(**common)
    filt = IteratedWindowUKF(horizon=h, iterations=1, **common)
    for k in range(len(ys)):
        a = filt.step(ys[k], us[k], Qs[k])
        b = ukf.step(ys[k], us[k], Qs[k])
        np.testing.assert_allclose(a.mean, b.mean, rtol=0, atol=TOL, err_msg=f'mean, k={k + 1}')
        np.testing.assert_allclose(a.cov, b.cov, rtol=0, atol=TOL, err_msg=f'cov, k={k + 1}')
        assert filt.last_nis == pytest.approx(ukf.last_nis, rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(filt.last_innovation, ukf.last_innovation, rtol=0, atol=TOL)
        window = filt.window()
        assert window.means.shape == (min(k + 1, h), 3)
        np.testing.assert_allclose(window.means[-1], a.mean, rtol=0, atol=TOL)    # newest block = filtered
        np.testing.assert_allclose(window.cov[-3:, -3:], a.cov, rtol=0, atol=TOL)


# ---- an independent plain-loop implementation on a scalar model ------------------------------------------
def f_scalar(x, u):
    return 0.8 * x + 0.6 * math.sin(x) + u


def h_scalar(x):
    return x + 0.15 * x ** 3


class DenseScalarIteration:
    """The iteration written out for n = p = 1 with plain Python floats: Kalman filter forward from the
    arrival prior, RTS back to x[s], relinearise every transition at the smoothed x[j-1] and every
    measurement at the smoothed x[j]; slide by one Kalman step with the oldest linearisations."""

    def __init__(self, Q, R, x0, P0, h, M, alpha=1.0, beta=2.0, kappa=0.0):
        self.R, self.h, self.M = R, h, M
        lam = alpha ** 2 * (1 + kappa) - 1
        self.c = 1 + lam
        self.wm = [lam / self.c, 0.5 / self.c, 0.5 / self.c]
        self.wc = [lam / self.c + 1 - alpha ** 2 + beta, 0.5 / self.c, 0.5 / self.c]
        self.prior = (x0, P0)
        self.entries = []          # per window sample: dict(u, Q, y, trans=(A, b, Lam), meas=(H, c, Om))
        self.smoothed = [(x0, P0)]  # marginals of x[s..k]

    def slr(self, g, m, P):
        r = math.sqrt(self.c * P)
        X = [m, m + r, m - r]
        Z = [g(x) for x in X]
        z = sum(w * v for w, v in zip(self.wm, Z))
        C = sum(w * (x - m) * (v - z) for w, x, v in zip(self.wc, X, Z))
        A = C / P
        Lam = sum(w * (v - z) ** 2 for w, v in zip(self.wc, Z)) - A * A * P
        return A, z - A * m, max(Lam, 0.0)

    def kalman(self, m, P, e):
        A, b, Lam = e['trans']
        H, c, Om = e['meas']
        mp, Pp = A * m + b, A * A * P + Lam + e['Q']
        S = H * H * Pp + Om + self.R
        K = Pp * H / S
        return mp, Pp, mp + K * (e['y'] - H * mp - c), Pp - K * K * S

    def step(self, y, u, Q):
        if len(self.entries) == self.h:
            _, _, m, P = self.kalman(*self.prior, self.entries[0])
            self.prior = (m, P)
            self.entries.pop(0)
            self.smoothed.pop(0)
        m, P = self.smoothed[-1]
        trans = self.slr(lambda x: f_scalar(x, u), m, P)
        A, b, Lam = trans
        meas = self.slr(h_scalar, A * m + b, A * A * P + Lam + Q)
        self.entries.append(dict(u=u, Q=Q, y=y, trans=trans, meas=meas))
        for it in range(self.M):
            m, P = self.prior
            forward = []
            for e in self.entries:
                mp, Pp, m, P = self.kalman(m, P, e)
                forward.append((mp, Pp, m, P))
            smoothed = [(forward[-1][2], forward[-1][3])]
            for j in range(len(self.entries) - 1, -1, -1):
                mf, Pf = self.prior if j == 0 else forward[j - 1][2:]
                mp, Pp = forward[j][:2]
                A = self.entries[j]['trans'][0]
                G = Pf * A / Pp
                ms, Ps = smoothed[0]
                smoothed.insert(0, (mf + G * (ms - mp), Pf + G * G * (Ps - Pp)))
            self.smoothed = smoothed
            if it < self.M - 1:
                for j, e in enumerate(self.entries):
                    e['trans'] = self.slr(lambda x, u=e['u']: f_scalar(x, u), *smoothed[j])
                    e['meas'] = self.slr(h_scalar, *smoothed[j + 1])
        return self.smoothed[-1]


@pytest.mark.parametrize('h', [1, 2, 3, 5])
@pytest.mark.parametrize('M', [1, 2, 3, 4])
def test_matches_an_independent_plain_loop_implementation(h, M):
    rng = np.random.default_rng(10 * h + M)
    steps = 25
    us = [float(v) for v in 0.7 * np.sin(0.4 * np.arange(steps))]
    Qs = [0.02 * (1.0 + 0.5 * math.cos(k)) for k in range(steps)]
    x, ys = 0.2, []
    for k in range(steps):
        x = f_scalar(x, us[k]) + math.sqrt(Qs[k]) * rng.standard_normal()
        ys.append(h_scalar(x) + 0.1 * rng.standard_normal())
    R, x0, P0 = 0.01, 0.0, 0.5
    dense = DenseScalarIteration(Qs[0], R, x0, P0, h, M)
    filt = IteratedWindowUKF(fx=lambda X, u: 0.8 * X + 0.6 * np.sin(X) + u, hx=lambda X: X + 0.15 * X ** 3,
                             Q=[[Qs[0]]], R=[[R]], x0=[x0], P0=[[P0]], horizon=h, iterations=M)
    for k in range(steps):
        want_m, want_P = dense.step(ys[k], us[k], Qs[k])
        got = filt.step([ys[k]], us[k], [[Qs[k]]])
        assert got.mean[0] == pytest.approx(want_m, abs=TOL), f'mean, k={k + 1}'
        assert got.cov[0, 0] == pytest.approx(want_P, abs=TOL), f'variance, k={k + 1}'
        window = filt.window()
        np.testing.assert_allclose(window.means[:, 0], [s[0] for s in dense.smoothed[1:]], rtol=0, atol=TOL)
        np.testing.assert_allclose(np.diagonal(window.cov), [s[1] for s in dense.smoothed[1:]], rtol=0, atol=TOL)
    if M > 1:   # the iteration does something here: the result is not the UKF's
        ukf = UnscentedKalmanFilter(fx=lambda X, u: 0.8 * X + 0.6 * np.sin(X) + u, hx=lambda X: X + 0.15 * X ** 3,
                                    Q=[[Qs[0]]], R=[[R]], x0=[x0], P0=[[P0]])
        last = [ukf.step([ys[k]], us[k], [[Qs[k]]]).mean[0] for k in range(steps)][-1]
        assert abs(last - filt.mean[0]) > 1e-6


# ---- one recursion ---------------------------------------------------------------------------------------
def stiction_fx(X, u):
    """x[k+1] = 0.9 x + u - a * 0.3 exp(-(x / 0.1)^2); the gain a matters only near x = 0."""
    x, a = X
    return np.vstack([0.9 * x + u - 0.3 * a * np.exp(-(x / 0.1) ** 2), a])


def sample_to_sample_change(filt, ys, us, stretch):
    published = np.array([filt.step(ys[k], us[k]).mean[1] for k in range(len(ys))])
    return float(np.sqrt(np.mean(np.diff(published[stretch]) ** 2)))


def stiction_problem():
    """150 samples near x = 0 (a informative, strongly nonlinear), then 150 far from it (a unobservable)."""
    rng = np.random.default_rng(4)
    steps = 300
    us = [float(v) for v in np.where(np.arange(steps) < 150, 0.03 * rng.standard_normal(steps),
                                     1.0 + 0.1 * np.sin(np.arange(steps)))]
    x, ys = 0.0, []
    for u in us:
        x = stiction_fx(np.array([[x], [1.0]]), u)[0, 0] + 0.005 * rng.standard_normal()
        ys.append([x + 0.01 * rng.standard_normal()])
    common = dict(fx=stiction_fx, measurement_matrix=[[1.0, 0.0]], Q=np.diag([2.5e-5, 1e-8]), R=[[1e-4]],
                  x0=[0.0, 0.3], P0=np.diag([1e-4, 1.0]))
    return ys, us, common, slice(200, steps)


def test_published_estimates_are_one_recursion_no_alternation():
    """Where the data say nothing about a, the UKF's estimate of it stands still; so does this filter's (one
    chain), for any h and M. The paper's RUKF alternates between its h interleaved recursions there."""
    ys, us, common, unobservable = stiction_problem()
    ukf = sample_to_sample_change(UnscentedKalmanFilter(**common), ys, us, unobservable)
    for h, M in ((4, 2), (4, 3), (8, 2)):
        ours = sample_to_sample_change(IteratedWindowUKF(horizon=h, iterations=M, **common), ys, us, unobservable)
        assert ours <= 1.5 * ukf + 1e-12, (h, M, ours, ukf)
    # The same criterion fails for the interleaved RUKF: the check can tell the two apart.
    paper = sample_to_sample_change(RecedingHorizonUKF(horizon=4, **common), ys, us, unobservable)
    assert paper > 10 * ukf + 1e-6, (paper, ukf)
