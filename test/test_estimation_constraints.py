"""Bound projection of a Gaussian mean (rukf_ros.estimation.constraints) against scipy.optimize's bounded
least-squares solver (lsq_linear, BVLS) on random instances, and its documented properties."""
import numpy as np
import pytest
from scipy.linalg import solve_triangular
from scipy.optimize import lsq_linear

from rukf_ros.estimation.constraints import Bounds, project_mean


def _random_instance(rng, d):
    Q, _ = np.linalg.qr(rng.standard_normal((d, d)))
    scales = 10.0 ** rng.uniform(-2, 1, d)              # condition numbers up to ~1e6 in P
    P = (Q * scales ** 2) @ Q.T
    P = 0.5 * (P + P.T)
    m = rng.standard_normal(d) * 3.0
    lower = np.full(d, -np.inf)
    upper = np.full(d, np.inf)
    for i in rng.choice(d, size=rng.integers(1, d + 1), replace=False):
        kind = rng.integers(3)
        centre = rng.standard_normal() * 2.0
        if kind in (0, 2):
            lower[i] = centre - rng.uniform(0.0, 1.0)
        if kind in (1, 2):
            upper[i] = centre + rng.uniform(0.0, 1.0)
    return m, P, Bounds(lower, upper)


def _reference(m, P, bounds):
    """argmin ||L^-1 (x - m)||^2 over the box, by scipy.optimize.lsq_linear (P = L L^T)."""
    L = np.linalg.cholesky(P)
    A = solve_triangular(L, np.eye(m.size), lower=True)
    result = lsq_linear(A, A @ m, bounds=(bounds.lower, bounds.upper), method='bvls', tol=1e-14,
                        lsmr_tol=None, max_iter=10_000)
    return result.x


def _objective(x, m, P):
    d = x - m
    return float(d @ np.linalg.solve(P, d))


@pytest.mark.parametrize('seed', range(40))
def test_projection_equals_scipy_bounded_least_squares(seed):
    rng = np.random.default_rng(seed)
    d = int(rng.integers(1, 13))
    m, P, bounds = _random_instance(rng, d)
    ours = project_mean(m, P, bounds)
    theirs = _reference(m, P, bounds)
    assert bounds.satisfied(ours)
    scale = 1.0 + np.abs(theirs).max()
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-8 * scale)
    assert _objective(ours, m, P) <= _objective(theirs, m, P) * (1 + 1e-9) + 1e-12


def test_feasible_mean_is_returned_unchanged():
    m = np.array([0.5, 0.2, -1.0])
    P = np.diag([1.0, 2.0, 3.0])
    x = project_mean(m, P, Bounds.on(3, lower={0: 0.0, 1: 0.0}))
    assert np.array_equal(x, m) and x is not m


def test_correlated_components_move_with_the_clipped_one():
    # x1 is pulled below its bound; x0, strongly correlated, follows by the conditional mean (x1 held at 0).
    m = np.array([1.0, -1.0])
    P = np.array([[1.0, 0.9], [0.9, 1.0]])
    x = project_mean(m, P, Bounds.on(2, lower={1: 0.0}))
    assert x[1] == 0.0
    assert x[0] == pytest.approx(1.0 + 0.9 * (0.0 + 1.0))


def test_a_bound_that_clipping_would_hold_is_released():
    # Clipping holds x0 at its lower bound, but the optimum leaves it free: the active set must release it.
    m = np.array([-0.1, -3.0])
    P = np.array([[1.0, 0.95], [0.95, 1.0]])
    bounds = Bounds.on(2, lower={0: 0.0, 1: 0.0})
    x = project_mean(m, P, bounds)
    np.testing.assert_allclose(x, _reference(m, P, bounds), atol=1e-10)
    assert x[0] > 0.0 and x[1] == 0.0


def test_window_bounds_tile_per_block():
    b = Bounds.on(5, lower={2: 0.0, 3: 0.0, 4: 0.0}).tiled(3)
    assert b.dimension == 15 and np.isneginf(b.lower[0]) and b.lower[7] == 0.0


@pytest.mark.parametrize('lower, upper, message', [
    ([0.0, 1.0], [1.0], 'differ in length'),
    ([np.nan], [1.0], 'must not be NaN'),
    ([2.0], [1.0], 'lower 2.0 > upper 1.0'),
])
def test_bad_bounds_are_refused(lower, upper, message):
    with pytest.raises(ValueError, match=message):
        Bounds(lower, upper)


def test_bad_shapes_and_values_are_refused():
    bounds = Bounds.on(2, lower={0: 0.0})
    with pytest.raises(ValueError, match='dimension 2, the mean 3'):
        project_mean(np.zeros(3), np.eye(3), bounds)
    with pytest.raises(ValueError, match=r'covariance must be \(2, 2\)'):
        project_mean(np.zeros(2), np.eye(3), bounds)
    with pytest.raises(ValueError, match='finite'):
        project_mean(np.array([-1.0, np.inf]), np.eye(2), bounds)

