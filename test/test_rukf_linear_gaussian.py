"""The RUKF is exact for linear-Gaussian models (receding-horizon window, start-up included).

With linear fx, hx the newest window block must equal the Kalman filter and every block (and every
cross-covariance) of the window must equal the Rauch-Tung-Striebel smoother p(x[s+1..k] | y[1..k]),
for every k including the short start-up windows. The KF/RTS reference below is written from the
textbook equations and shares no code with rukf_ros.estimation.
"""
import numpy as np
import pytest

from rukf_ros.estimation import RecedingHorizonUKF, UnscentedKalmanFilter

TOL = 1e-9


def random_spd(rng, d, scale=1.0):
    G = rng.standard_normal((d, d))
    return scale * (G @ G.T / d + 0.2 * np.eye(d))


def random_model(rng, n, p, q=2):
    A = rng.standard_normal((n, n))
    A *= 0.95 / max(1e-9, np.max(np.abs(np.linalg.eigvals(A))))  # stable, but not trivially so
    B = rng.standard_normal((n, q))
    H = rng.standard_normal((p, n))
    return A, B, H


def kalman_rts_reference(A, B, H, Qs, R, x0, P0, ys, us):
    """Textbook KF, then for each k the RTS smoother over samples 1..k.

    Returns filtered (means, covs), predictions, and a function giving the smoothed joint
    distribution of samples j0..k given y[1..k] (1-based sample indices).
    """
    T = len(ys)
    m_f, P_f, m_p, P_p, innov, nis = [x0], [P0], [None], [None], [], []
    for k in range(T):
        mp = A @ m_f[-1] + B @ us[k]
        Pp = A @ P_f[-1] @ A.T + Qs[k]
        S = H @ Pp @ H.T + R
        K = np.linalg.solve(S, H @ Pp).T
        e = ys[k] - H @ mp
        m_f.append(mp + K @ e)
        P_f.append(Pp - K @ S @ K.T)
        m_p.append(mp)
        P_p.append(Pp)
        innov.append(e)
        nis.append(float(e @ np.linalg.solve(S, e)))

    def smoothed_window(j0, k):
        n = x0.shape[0]
        m_s = {k: m_f[k]}
        P_s = {k: P_f[k]}
        gains = {}
        for j in range(k - 1, j0 - 1, -1):
            G = np.linalg.solve(P_p[j + 1], A @ P_f[j]).T     # P_f A^T P_p^-1
            gains[j] = G
            m_s[j] = m_f[j] + G @ (m_s[j + 1] - m_p[j + 1])
            P_s[j] = P_f[j] + G @ (P_s[j + 1] - P_p[j + 1]) @ G.T
        L = k - j0 + 1
        cov = np.zeros((n * L, n * L))
        for a in range(j0, k + 1):
            cross = P_s[a]
            ia = (a - j0) * n
            cov[ia:ia + n, ia:ia + n] = P_s[a]
            # cov(x[a], x[b] | y[1..k]) = G_a ... G_{b-1} P_s[b] for a < b
            chain = np.eye(n)
            for b in range(a + 1, k + 1):
                chain = chain @ gains[b - 1]
                cross = chain @ P_s[b]
                ib = (b - j0) * n
                cov[ia:ia + n, ib:ib + n] = cross
                cov[ib:ib + n, ia:ia + n] = cross.T
        return np.array([m_s[j] for j in range(j0, k + 1)]), cov

    return np.array(m_f[1:]), np.array(P_f[1:]), np.array(innov), np.array(nis), smoothed_window


def linear_problem(n, p, h, seed, steps_after_fill=6, per_step_q=True):
    rng = np.random.default_rng(seed)
    A, B, H = random_model(rng, n, p)
    T = h + steps_after_fill
    Q = random_spd(rng, n, 0.1)
    Qs = np.array([random_spd(rng, n, 0.1) for _ in range(T)]) if per_step_q else np.repeat(Q[None], T, 0)
    R = random_spd(rng, p, 0.2)
    x0 = rng.standard_normal(n)
    P0 = random_spd(rng, n)
    us = rng.standard_normal((T, B.shape[1]))
    # Data from the model itself, so the innovations are of the size the filter expects.
    x = x0 + np.linalg.cholesky(P0) @ rng.standard_normal(n)
    ys = np.empty((T, p))
    for k in range(T):
        x = A @ x + B @ us[k] + np.linalg.cholesky(Qs[k]) @ rng.standard_normal(n)
        ys[k] = H @ x + np.linalg.cholesky(R) @ rng.standard_normal(p)
    return dict(A=A, B=B, H=H, Q=Q, Qs=Qs, R=R, x0=x0, P0=P0, us=us, ys=ys)


CASES = [  # (n, p, h): n 1..6, p 1..3, h 1..8
    (1, 1, 1), (1, 1, 5), (1, 2, 3), (2, 1, 2), (2, 3, 8), (3, 1, 4), (3, 2, 1),
    (4, 3, 6), (5, 1, 4), (5, 2, 8), (6, 1, 3), (6, 3, 7),
]


@pytest.mark.parametrize('per_step_q', [True, False], ids=['per-step-Q', 'constant-Q'])
@pytest.mark.parametrize('n,p,h', CASES)
def test_rukf_equals_kalman_filter_and_rts_smoother(n, p, h, per_step_q):
    prob = linear_problem(n, p, h, seed=1000 * n + 100 * p + h, per_step_q=per_step_q)
    A, B, H = prob['A'], prob['B'], prob['H']
    ref_m, ref_P, ref_e, ref_nis, smoothed = kalman_rts_reference(
        A, B, H, prob['Qs'], prob['R'], prob['x0'], prob['P0'], prob['ys'], prob['us'])
    rukf = RecedingHorizonUKF(fx=lambda X, u: A @ X + (B @ u)[:, None], hx=lambda X: H @ X,
                              Q=prob['Q'], R=prob['R'], x0=prob['x0'], P0=prob['P0'], horizon=h)
    for k in range(len(prob['ys'])):
        est = rukf.step(prob['ys'][k], prob['us'][k], prob['Qs'][k] if per_step_q else None)
        np.testing.assert_allclose(est.mean, ref_m[k], rtol=0, atol=TOL, err_msg=f'filtered mean, k={k + 1}')
        np.testing.assert_allclose(est.cov, ref_P[k], rtol=0, atol=TOL, err_msg=f'filtered cov, k={k + 1}')
        np.testing.assert_allclose(rukf.last_innovation, ref_e[k], rtol=0, atol=TOL)
        assert rukf.last_nis == pytest.approx(ref_nis[k], rel=1e-9, abs=TOL)
        L = min(k + 1, h)
        window = rukf.window()
        assert window.means.shape == (L, n) and window.cov.shape == (n * L, n * L)
        want_means, want_cov = smoothed(k + 1 - L + 1, k + 1)
        np.testing.assert_allclose(window.means, want_means, rtol=0, atol=TOL, err_msg=f'smoothed means, k={k + 1}')
        np.testing.assert_allclose(window.cov, want_cov, rtol=0, atol=TOL, err_msg=f'smoothed joint cov, k={k + 1}')


@pytest.mark.parametrize('alpha,beta,kappa', [(1.0, 2.0, 0.0), (0.5, 0.0, 1.0), (0.3, 2.0, -0.5)])
def test_exactness_does_not_depend_on_sigma_point_scaling(alpha, beta, kappa):
    n, p, h = 3, 2, 4
    prob = linear_problem(n, p, h, seed=7)
    A, B, H = prob['A'], prob['B'], prob['H']
    ref_m, ref_P, _, _, smoothed = kalman_rts_reference(
        A, B, H, prob['Qs'], prob['R'], prob['x0'], prob['P0'], prob['ys'], prob['us'])
    kw = dict(fx=lambda X, u: A @ X + (B @ u)[:, None], hx=lambda X: H @ X, Q=prob['Q'], R=prob['R'],
              x0=prob['x0'], P0=prob['P0'], alpha=alpha, beta=beta, kappa=kappa)
    rukf = RecedingHorizonUKF(horizon=h, **kw)
    ukf = UnscentedKalmanFilter(**kw)
    out = rukf.filter(prob['ys'], prob['us'], prob['Qs'])
    out_ukf = ukf.filter(prob['ys'], prob['us'], prob['Qs'])
    for result in (out, out_ukf):
        np.testing.assert_allclose(result.means, ref_m, rtol=0, atol=TOL)
        np.testing.assert_allclose(result.covs, ref_P, rtol=0, atol=TOL)
    want_means, want_cov = smoothed(len(prob['ys']) - h + 1, len(prob['ys']))
    np.testing.assert_allclose(rukf.window().means, want_means, rtol=0, atol=TOL)
    np.testing.assert_allclose(rukf.window().cov, want_cov, rtol=0, atol=TOL)


def test_extra_process_covariance_dq_is_added_to_every_step():
    n, p, h = 2, 1, 3
    prob = linear_problem(n, p, h, seed=11)
    A, B, H = prob['A'], prob['B'], prob['H']
    dQ = random_spd(np.random.default_rng(3), n, 0.05)
    ref_m, ref_P, _, _, _ = kalman_rts_reference(
        A, B, H, prob['Qs'] + dQ, prob['R'], prob['x0'], prob['P0'], prob['ys'], prob['us'])
    rukf = RecedingHorizonUKF(fx=lambda X, u: A @ X + (B @ u)[:, None], hx=lambda X: H @ X, Q=prob['Q'],
                              R=prob['R'], x0=prob['x0'], P0=prob['P0'], horizon=h, dQ=dQ)
    out = rukf.filter(prob['ys'], prob['us'], prob['Qs'])
    np.testing.assert_allclose(out.means, ref_m, rtol=0, atol=TOL)
    np.testing.assert_allclose(out.covs, ref_P, rtol=0, atol=TOL)


def test_the_reference_itself_is_not_trivial():
    """Guard against a vacuous comparison: smoothing changes the estimate, the window prior matters."""
    prob = linear_problem(3, 1, 4, seed=5)
    _, ref_P, _, _, smoothed = kalman_rts_reference(
        prob['A'], prob['B'], prob['H'], prob['Qs'], prob['R'], prob['x0'], prob['P0'], prob['ys'], prob['us'])
    T = len(prob['ys'])
    means, cov = smoothed(T - 3, T)
    filtered_first = ref_P[T - 4]
    assert np.abs(cov[:3, :3] - filtered_first).max() > 1e-3  # smoothed block differs from filtered
