"""A linear measurement given as ``measurement_matrix=H`` (closed-form update) against ``hx=lambda X: H @ X``.

The unscented transform reproduces a linear map exactly, so both must give the same filter to rounding,
step by step, on NONLINEAR process models (the time update still runs on sigma points): means, covariances,
smoothed windows, NIS and innovations, for the UKF and the RUKF (several n, p, h, start-up windows
included). On linear-Gaussian models the closed-form path must also equal the textbook Kalman filter and
RTS smoother of ``test_rukf_linear_gaussian`` (an independent reference sharing no code with the filters).
"""
import numpy as np
import pytest
from test_rukf_linear_gaussian import TOL, kalman_rts_reference, linear_problem, random_spd

from rukf_ros.estimation import RecedingHorizonUKF, UnscentedKalmanFilter

# Relative to the scale of the compared quantity: both paths round differently, nothing more.
RTOL = 1e-10


def nonlinear_fx(n, rng):
    """A smooth, mildly nonlinear, input-driven transition (n, m) -> (n, m) that mixes all states."""
    A = rng.standard_normal((n, n))
    A *= 0.9 / max(1e-9, np.max(np.abs(np.linalg.eigvals(A))))
    B = rng.standard_normal(n)
    W = rng.standard_normal((n, n)) / np.sqrt(n)

    def fx(X, u):
        return A @ X + 0.3 * np.sin(W @ X) + 0.2 * np.tanh(X[:1] * X[-1:]) + B[:, None] * u

    return fx


def nonlinear_problem(n, p, steps, seed, H=None):
    rng = np.random.default_rng(seed)
    fx = nonlinear_fx(n, rng)
    dense = rng.standard_normal((p, n))
    H = dense if H is None else H
    Q, R, P0 = random_spd(rng, n, 0.05), random_spd(rng, p, 0.1), random_spd(rng, n, 0.5)
    x0 = rng.standard_normal(n)
    us = rng.standard_normal(steps)
    Qs = np.array([random_spd(rng, n, 0.05) for _ in range(steps)])
    x = x0 + np.linalg.cholesky(P0) @ rng.standard_normal(n)
    ys = np.empty((steps, p))
    for k in range(steps):
        x = fx(x[:, None], us[k])[:, 0] + np.linalg.cholesky(Qs[k]) @ rng.standard_normal(n)
        ys[k] = H @ x + np.linalg.cholesky(R) @ rng.standard_normal(p)
    return dict(fx=fx, H=H, Q=Q, R=R, x0=x0, P0=P0, us=us, Qs=Qs, ys=ys)


def assert_close(actual, desired, what):
    scale = max(1.0, float(np.abs(desired).max(initial=0.0)))
    np.testing.assert_allclose(actual, desired, rtol=0, atol=RTOL * scale, err_msg=what)


def assert_same_filter(by_matrix, by_function, what):
    assert_close(by_matrix.mean, by_function.mean, f'mean, {what}')
    assert_close(by_matrix.cov, by_function.cov, f'cov, {what}')
    assert_close(by_matrix.last_innovation, by_function.last_innovation, f'innovation, {what}')
    assert by_matrix.last_nis == pytest.approx(by_function.last_nis, rel=RTOL, abs=RTOL), f'NIS, {what}'


def selection_rows(n, p, seed):
    """A measurement that picks p distinct states (rows of the identity, in a shuffled order)."""
    return np.eye(n)[np.random.default_rng(seed).permutation(n)[:p]]


FILTER_CASES = [  # (n, p, h); h = None is the UKF
    (1, 1, None), (3, 2, None), (5, 1, None), (6, 3, None),
    (1, 1, 1), (2, 1, 3), (3, 2, 4), (5, 1, 4), (5, 2, 8), (4, 3, 2), (6, 1, 16),
]


@pytest.mark.parametrize('selection', [False, True], ids=['dense-H', 'H-picks-states'])
@pytest.mark.parametrize('per_step_q', [True, False], ids=['per-step-Q', 'constant-Q'])
@pytest.mark.parametrize('n,p,h', FILTER_CASES)
def test_measurement_matrix_equals_unscented_update_on_a_nonlinear_model(n, p, h, per_step_q, selection):
    """Dense H takes the products H S, H S H^T; an H of identity rows takes the indexing shortcut."""
    steps = (h or 1) + 12                                  # the start-up windows and a dozen full ones
    seed = 100 * n + 10 * p + (h or 0)
    prob = nonlinear_problem(n, p, steps, seed=seed, H=selection_rows(n, p, seed) if selection else None)
    H = prob['H']
    common = dict(fx=prob['fx'], Q=prob['Q'], R=prob['R'], x0=prob['x0'], P0=prob['P0'])
    if h is None:
        by_matrix = UnscentedKalmanFilter(measurement_matrix=H, **common)
        by_function = UnscentedKalmanFilter(hx=lambda X: H @ X, **common)
    else:
        by_matrix = RecedingHorizonUKF(measurement_matrix=H, horizon=h, **common)
        by_function = RecedingHorizonUKF(hx=lambda X: H @ X, horizon=h, **common)
    moved = 0.0
    for k in range(steps):
        Q = prob['Qs'][k] if per_step_q else None
        by_matrix.step(prob['ys'][k], float(prob['us'][k]), Q)
        by_function.step(prob['ys'][k], float(prob['us'][k]), Q)
        assert_same_filter(by_matrix, by_function, f'k={k + 1}')
        if h is not None:
            window, want = by_matrix.window(), by_function.window()
            assert window.means.shape == (min(k + 1, h), n)
            assert_close(window.means, want.means, f'window means, k={k + 1}')
            assert_close(window.cov, want.cov, f'window cov, k={k + 1}')
        moved = max(moved, float(np.abs(by_function.mean - prob['x0']).max()))
    assert moved > 1e-2                                     # the comparison is not of two idle filters
    assert by_matrix.repair_count == by_function.repair_count == 0


@pytest.mark.parametrize('n,p,h', [(1, 1, 1), (2, 1, 2), (3, 2, 4), (4, 3, 6), (5, 1, 4), (6, 3, 7)])
def test_measurement_matrix_rukf_equals_kalman_filter_and_rts_smoother(n, p, h):
    prob = linear_problem(n, p, h, seed=1000 * n + 100 * p + h)
    A, B, H = prob['A'], prob['B'], prob['H']
    ref_m, ref_P, ref_e, ref_nis, smoothed = kalman_rts_reference(
        A, B, H, prob['Qs'], prob['R'], prob['x0'], prob['P0'], prob['ys'], prob['us'])
    common = dict(fx=lambda X, u: A @ X + (B @ u)[:, None], measurement_matrix=H, Q=prob['Q'], R=prob['R'],
                  x0=prob['x0'], P0=prob['P0'])
    rukf = RecedingHorizonUKF(horizon=h, **common)
    ukf = UnscentedKalmanFilter(**common)
    for k in range(len(prob['ys'])):
        for filt in (rukf, ukf):
            est = filt.step(prob['ys'][k], prob['us'][k], prob['Qs'][k])
            name = type(filt).__name__
            np.testing.assert_allclose(est.mean, ref_m[k], rtol=0, atol=TOL, err_msg=f'{name} mean, k={k + 1}')
            np.testing.assert_allclose(est.cov, ref_P[k], rtol=0, atol=TOL, err_msg=f'{name} cov, k={k + 1}')
            np.testing.assert_allclose(filt.last_innovation, ref_e[k], rtol=0, atol=TOL)
            assert filt.last_nis == pytest.approx(ref_nis[k], rel=1e-9, abs=TOL)
        L = min(k + 1, h)
        want_means, want_cov = smoothed(k + 1 - L + 1, k + 1)
        np.testing.assert_allclose(rukf.window().means, want_means, rtol=0, atol=TOL, err_msg=f'window, k={k + 1}')
        np.testing.assert_allclose(rukf.window().cov, want_cov, rtol=0, atol=TOL, err_msg=f'window, k={k + 1}')


def linear_kwargs(n=3, p=2):
    rng = np.random.default_rng(0)
    return dict(fx=lambda X, u: X, Q=0.1 * np.eye(n), R=random_spd(rng, p), x0=np.zeros(n), P0=np.eye(n))


@pytest.mark.parametrize('cls', [UnscentedKalmanFilter, RecedingHorizonUKF])
@pytest.mark.parametrize('bad,why', [
    (np.ones((3, 2)), 'shape'),          # transposed
    (np.ones((2, 4)), 'shape'),          # n wrong
    (np.ones((1, 3)), 'shape'),          # p wrong (R is 2 x 2)
    (np.ones(3), 'shape'),               # a vector is not (p, n)
    (np.array([[1.0, np.nan, 0.0], [0.0, 1.0, 0.0]]), 'NaN'),
    (np.array([[1.0, 0.0, np.inf], [0.0, 1.0, 0.0]]), 'NaN or Inf'),
    ([['a', 'b', 'c'], ['d', 'e', 'f']], 'numeric'),
])
def test_bad_measurement_matrix_is_rejected_by_name(cls, bad, why):
    with pytest.raises(ValueError, match=f'measurement_matrix.*{why}'):
        cls(measurement_matrix=bad, **linear_kwargs())


@pytest.mark.parametrize('cls', [UnscentedKalmanFilter, RecedingHorizonUKF])
def test_exactly_one_of_hx_and_measurement_matrix(cls):
    H = np.eye(2, 3)
    with pytest.raises(ValueError, match='exactly one of hx .* measurement_matrix'):
        cls(hx=lambda X: H @ X, measurement_matrix=H, **linear_kwargs())
    with pytest.raises(ValueError, match='exactly one of hx .* measurement_matrix'):
        cls(**linear_kwargs())


def test_measurement_matrix_is_copied_not_referenced():
    H = np.eye(2, 3)
    kw = linear_kwargs()
    filt = UnscentedKalmanFilter(measurement_matrix=H, **kw)
    reference = UnscentedKalmanFilter(measurement_matrix=np.eye(2, 3), **kw)
    H[0, 0] = 5.0                                            # the caller's array changes afterwards
    y = np.array([0.3, -0.2])
    filt.step(y)
    reference.step(y)
    np.testing.assert_array_equal(filt.mean, reference.mean)
