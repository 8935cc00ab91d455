"""The iterated window UKF is exact for linear-Gaussian models, for every horizon and number of passes.

With linear fx and hx the statistical linear regressions are exact, so whatever the linearisation points
are, the newest block must be the Kalman filter and the window must be the Rauch-Tung-Striebel smoother
p(x[k-L+1..k] | y[1..k]): means, marginal covariances and the joint covariance of the window, at every
step including the short start-up windows, for n = 1..6, p = 1..3, h = 1..8, M = 1..4. The reference
below is the textbook KF/RTS written out here, sharing no code with rukf_ros.estimation.
"""
import numpy as np
import pytest

from rukf_ros.estimation import IteratedWindowUKF

TOL = 1e-9


def spd(rng, d, scale):
    G = rng.standard_normal((d, d))
    return scale * (G @ G.T / d + 0.25 * np.eye(d))


def problem(n, p, steps, seed):
    """A stable random model x[k] = A x[k-1] + w_k + v, y = H x + e with a known offset w_k per step,
    per-step Q, and data simulated from it."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A *= 0.9 / max(1e-9, np.max(np.abs(np.linalg.eigvals(A))))
    H = rng.standard_normal((p, n))
    Qs = np.array([spd(rng, n, 0.1) for _ in range(steps)])
    R = spd(rng, p, 0.3)
    x0 = rng.standard_normal(n)
    P0 = spd(rng, n, 1.0)
    offsets = rng.standard_normal((steps, n))
    x = x0 + np.linalg.cholesky(P0) @ rng.standard_normal(n)
    ys = np.empty((steps, p))
    for k in range(steps):
        x = A @ x + offsets[k] + np.linalg.cholesky(Qs[k]) @ rng.standard_normal(n)
        ys[k] = H @ x + np.linalg.cholesky(R) @ rng.standard_normal(p)
    return A, H, Qs, R, x0, P0, offsets, ys


def kalman_filter(A, H, Qs, R, x0, P0, offsets, ys):
    """Filtered and predicted means/covariances of samples 1..T (index 0 = the prior of sample 0)."""
    mf, Pf, mp, Pp = [x0], [P0], [None], [None]
    for k in range(len(ys)):
        m = A @ mf[-1] + offsets[k]
        P = A @ Pf[-1] @ A.T + Qs[k]
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        mf.append(m + K @ (ys[k] - H @ m))
        Pf.append(P - K @ S @ K.T)
        mp.append(m)
        Pp.append(P)
    return mf, Pf, mp, Pp


def rts_window(A, mf, Pf, mp, Pp, first, k):
    """RTS smoother over samples 0..k given y[1..k]: means (L, n) and joint covariance (nL, nL) of samples
    first..k; cov(x_a, x_b) = G_a G_{a+1} .. G_{b-1} P^s_b for a < b."""
    n = A.shape[0]
    ms, Ps, G = {k: mf[k]}, {k: Pf[k]}, {}
    for j in range(k - 1, first - 1, -1):
        G[j] = Pf[j] @ A.T @ np.linalg.inv(Pp[j + 1])
        ms[j] = mf[j] + G[j] @ (ms[j + 1] - mp[j + 1])
        Ps[j] = Pf[j] + G[j] @ (Ps[j + 1] - Pp[j + 1]) @ G[j].T
    L = k - first + 1
    joint = np.zeros((n * L, n * L))
    for a in range(first, k + 1):
        ia = (a - first) * n
        joint[ia:ia + n, ia:ia + n] = Ps[a]
        chain = np.eye(n)
        for b in range(a + 1, k + 1):
            chain = chain @ G[b - 1]
            ib = (b - first) * n
            joint[ia:ia + n, ib:ib + n] = chain @ Ps[b]
            joint[ib:ib + n, ia:ia + n] = (chain @ Ps[b]).T
    return np.array([ms[j] for j in range(first, k + 1)]), joint


def make_filter(kind, A, H, Qs, R, x0, P0, h, M, batched):
    n = A.shape[0]

    def fx(X, offset):
        return A @ X + np.asarray(offset).reshape(n, -1)

    measurement = dict(hx=lambda X: H @ X) if kind == 'hx' else dict(measurement_matrix=H)
    batch = (lambda us, m: np.repeat(np.stack(us, axis=1), m, axis=1)) if batched else None
    return IteratedWindowUKF(fx=fx, Q=Qs[0], R=R, x0=x0, P0=P0, horizon=h, iterations=M, input_batch=batch,
                             **measurement)


def check(n, p, h, M, kind='hx', batched=True, seed=0, picking=False):
    steps = h + 4
    A, H, Qs, R, x0, P0, offsets, ys = problem(n, p, steps, seed)
    if picking:   # H picks states (the filters' indexing path)
        H = np.eye(n)[np.sort(np.random.default_rng(seed).choice(n, p, replace=False))]
    filt = make_filter(kind, A, H, Qs, R, x0, P0, h, M, batched)
    mf, Pf, mp, Pp = kalman_filter(A, H, Qs, R, x0, P0, offsets, ys)
    for k in range(1, steps + 1):
        est = filt.step(ys[k - 1], offsets[k - 1], Qs[k - 1])
        where = f'n={n} p={p} h={h} M={M} {kind} k={k}'
        np.testing.assert_allclose(est.mean, mf[k], rtol=0, atol=TOL, err_msg=f'filtered mean, {where}')
        np.testing.assert_allclose(est.cov, Pf[k], rtol=0, atol=TOL, err_msg=f'filtered cov, {where}')
        L = min(k, h)
        want_means, want_joint = rts_window(A, mf, Pf, mp, Pp, k - L + 1, k)
        window = filt.window()
        assert window.means.shape == (L, n) and window.cov.shape == (n * L, n * L)
        np.testing.assert_allclose(window.means, want_means, rtol=0, atol=TOL, err_msg=f'window means, {where}')
        np.testing.assert_allclose(window.cov, want_joint, rtol=0, atol=TOL, err_msg=f'window cov, {where}')
    assert filt.repair_count == 0


CASES = [  # (n, p, h, M): every n 1..6, p 1..3, h 1..8, M 1..4 appears
    (1, 1, 1, 1), (1, 1, 5, 3), (1, 2, 8, 2), (2, 1, 2, 4), (2, 3, 7, 1), (3, 1, 4, 2), (3, 2, 1, 3),
    (4, 3, 6, 4), (5, 1, 4, 3), (5, 2, 3, 2), (6, 1, 8, 2), (6, 3, 5, 4),
]


@pytest.mark.parametrize('n,p,h,M', CASES)
@pytest.mark.parametrize('kind', ['hx', 'matrix'])
def test_filter_and_window_equal_kalman_and_rts(n, p, h, M, kind):
    check(n, p, h, M, kind)


@pytest.mark.parametrize('seed', range(12))
def test_random_sweep_of_dimensions_horizons_and_passes(seed):
    rng = np.random.default_rng(1000 + seed)
    n, p, h, M = int(rng.integers(1, 7)), int(rng.integers(1, 4)), int(rng.integers(1, 9)), int(rng.integers(1, 5))
    kind = ('hx', 'matrix', 'picked')[seed % 3]
    check(n, max(1, min(p, n)) if kind == 'picked' else p, h, M, 'hx' if kind == 'hx' else 'matrix',
          batched=bool(seed % 2), seed=seed, picking=kind == 'picked')


@pytest.mark.parametrize('batched', [True, False])
def test_inputs_that_differ_per_step_with_and_without_a_batch(batched):
    """The per-step offsets differ, so without ``input_batch`` every window transition needs its own fx call;
    both ways give the KF/RTS."""
    check(3, 1, 5, 3, 'hx', batched=batched, seed=7)


def test_fx_calls_per_pass_with_a_batch():
    """All h transitions of a relinearisation go through fx in one call: 1 + (M - 1) calls per full step."""
    n, p, h, M = 3, 1, 4, 3
    A, H, Qs, R, x0, P0, offsets, ys = problem(n, p, 12, 3)
    calls = []

    def fx(X, offset):
        calls.append(X.shape[1])
        return A @ X + np.asarray(offset).reshape(n, -1)

    filt = IteratedWindowUKF(fx=fx, measurement_matrix=H, Q=Qs[0], R=R, x0=x0, P0=P0, horizon=h, iterations=M,
                             input_batch=lambda us, m: np.repeat(np.stack(us, axis=1), m, axis=1))
    for k in range(12):
        filt.step(ys[k], offsets[k])
    per_step = 1 + (M - 1)
    assert len(calls) == 12 * per_step
    assert calls[-per_step:] == [2 * n + 1] + [h * (2 * n + 1)] * (M - 1)
