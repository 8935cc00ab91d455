"""Sigma-point identities, the statistical linear regression they give, and agreement with filterpy's points."""
import numpy as np
import pytest
from filterpy.kalman import MerweScaledSigmaPoints as FilterpyPoints
from scipy.linalg import block_diag

from rukf_ros.estimation import MerweScaledSigmaPoints, statistical_linear_regression

SCALINGS = [(1.0, 2.0, 0.0), (0.5, 2.0, 0.0), (1e-3, 2.0, 0.0), (1.0, 0.0, 3.0), (0.8, 1.0, -0.5)]
DIMS = [1, 2, 5, 12, 40]  # 40 exercises the large-dimension spread path


def random_gaussian(rng, d):
    G = rng.standard_normal((d, d))
    return rng.standard_normal(d), G @ G.T / d + 0.1 * np.eye(d)


@pytest.mark.parametrize('alpha,beta,kappa', SCALINGS)
@pytest.mark.parametrize('n', DIMS)
def test_weights_follow_eq_17(n, alpha, beta, kappa):
    points = MerweScaledSigmaPoints(n, alpha, beta, kappa)
    lam = alpha ** 2 * (n + kappa) - n
    assert points.num_points == 2 * n + 1
    assert points.wm.sum() == pytest.approx(1.0, abs=1e-9)
    assert points.wc.sum() == pytest.approx(1.0 + 1.0 - alpha ** 2 + beta, abs=1e-9)
    assert points.wm[0] == pytest.approx(lam / (n + lam))
    assert points.wc[0] == pytest.approx(lam / (n + lam) + 1.0 - alpha ** 2 + beta)
    np.testing.assert_allclose(points.wm[1:], 1.0 / (2.0 * (n + lam)))
    np.testing.assert_allclose(points.wc[1:], 1.0 / (2.0 * (n + lam)))


@pytest.mark.parametrize('alpha,beta,kappa', SCALINGS)
@pytest.mark.parametrize('n', DIMS)
def test_sigma_points_reproduce_mean_and_covariance(n, alpha, beta, kappa):
    mean, cov = random_gaussian(np.random.default_rng(n), n)
    points = MerweScaledSigmaPoints(n, alpha, beta, kappa)
    chi = points.sigma_points(mean, cov)
    assert chi.shape == (n, 2 * n + 1)
    tol = 1e-10 / min(1.0, alpha) ** 2  # cancellation grows like 1/alpha^2
    np.testing.assert_allclose(chi @ points.wm, mean, rtol=0, atol=tol)
    deviations = chi - mean[:, None]
    np.testing.assert_allclose((deviations * points.wc) @ deviations.T, cov, rtol=0, atol=tol)


def regress(points, g, means, covs):
    """SLR of g (vectorised over columns) w.r.t. the Gaussians N(means[k], covs[k]), all in one call."""
    factors = np.array([np.linalg.cholesky(c) for c in covs])
    images = np.array([g(m[:, None] + points.spread(f)) for m, f in zip(means, factors)])
    return statistical_linear_regression(images, block_diag(*factors), points)


@pytest.mark.parametrize('alpha,beta,kappa', SCALINGS)
@pytest.mark.parametrize('n', [1, 3, 6, 40])
def test_regression_of_an_affine_map_is_the_map(n, alpha, beta, kappa):
    """g(x) = A x + b: slope A, mean A m + b, residual covariance 0, for each Gaussian of a stack."""
    rng = np.random.default_rng(100 + n)
    gaussians = [random_gaussian(rng, n) for _ in range(3)]
    d = 3
    A = rng.standard_normal((d, n))
    b = rng.standard_normal(d)
    points = MerweScaledSigmaPoints(n, alpha, beta, kappa)
    slope, mean, residual = regress(points, lambda X: A @ X + b[:, None], [g[0] for g in gaussians],
                                    [g[1] for g in gaussians])
    tol = 1e-9 / min(1.0, alpha) ** 2
    for k, (m, _) in enumerate(gaussians):
        np.testing.assert_allclose(slope[k], A, rtol=0, atol=tol)
        np.testing.assert_allclose(mean[k], A @ m + b, rtol=0, atol=tol)
        np.testing.assert_allclose(residual[k], np.zeros((d, d)), rtol=0, atol=tol)


@pytest.mark.parametrize('alpha,beta,kappa', SCALINGS)
def test_regression_terms_equal_the_moment_definitions(alpha, beta, kappa):
    """A = cov(x, g)^T P^-1 and Lambda = cov(g) - A P A^T computed from the weighted moments directly."""
    n = 4
    rng = np.random.default_rng(5)
    m, P = random_gaussian(rng, n)
    points = MerweScaledSigmaPoints(n, alpha, beta, kappa)

    def g(X):
        return np.vstack([np.sin(X[0]) * X[1], X[2] ** 2 - X[3]])

    chi = points.sigma_points(m, P)
    images = g(chi)
    z = images @ points.wm
    C = ((chi - m[:, None]) * points.wc) @ (images - z[:, None]).T
    A = np.linalg.solve(P, C).T
    Lam = ((images - z[:, None]) * points.wc) @ (images - z[:, None]).T - A @ P @ A.T
    slope, mean, residual = regress(points, g, [m], [P])
    np.testing.assert_allclose(slope[0], A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(mean[0], z, rtol=1e-12, atol=1e-12)
    floor = np.linalg.eigvalsh(Lam).min() < 0     # wc_0 < 0 sets may give an indefinite moment form
    if not floor:
        np.testing.assert_allclose(residual[0], Lam, rtol=1e-8, atol=1e-12)
    assert np.linalg.eigvalsh(residual[0]).min() >= -1e-12


def test_regression_of_a_square_matches_the_closed_form():
    """x ~ N(mu, s^2), g = x^2: slope 2 mu, mean mu^2 + s^2, residual Var[x^2] - (2 mu)^2 s^2 = 2 s^4.

    Julier's set (alpha = 1, beta = 0, n + kappa = 3) matches the Gaussian's fourth moment, so all are exact.
    """
    mu, s2 = 0.7, 0.3
    points = MerweScaledSigmaPoints(1, alpha=1.0, beta=0.0, kappa=2.0)
    slope, mean, residual = regress(points, lambda X: X ** 2, [np.array([mu])], [np.array([[s2]])])
    assert slope[0, 0, 0] == pytest.approx(2 * mu, rel=1e-12)
    assert mean[0, 0] == pytest.approx(mu ** 2 + s2, rel=1e-12)
    assert residual[0, 0, 0] == pytest.approx(2 * s2 ** 2, rel=1e-12)


@pytest.mark.parametrize('alpha,beta,kappa', SCALINGS)
def test_agrees_with_filterpy(alpha, beta, kappa):
    n = 4
    mean, cov = random_gaussian(np.random.default_rng(9), n)
    ours = MerweScaledSigmaPoints(n, alpha, beta, kappa)
    theirs = FilterpyPoints(n, alpha=alpha, beta=beta, kappa=kappa)
    np.testing.assert_allclose(ours.wm, theirs.Wm, rtol=1e-13)
    np.testing.assert_allclose(ours.wc, theirs.Wc, rtol=1e-13)
    np.testing.assert_allclose(ours.sigma_points(mean, cov), theirs.sigma_points(mean, cov).T, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize('kwargs,name', [
    (dict(n=0), 'n'), (dict(n=2.5), 'n'), (dict(n=3, alpha=0.0), 'alpha'), (dict(n=3, alpha=-1.0), 'alpha'),
    (dict(n=3, kappa=-3.0), 'kappa'), (dict(n=3, beta=float('nan')), 'beta'), (dict(n=3, alpha=float('inf')), 'alpha'),
])
def test_bad_parameters_are_rejected(kwargs, name):
    with pytest.raises(ValueError, match=name):
        MerweScaledSigmaPoints(**kwargs)


def test_bad_sigma_point_arguments_are_rejected():
    points = MerweScaledSigmaPoints(2)
    with pytest.raises(ValueError, match='mean'):
        points.sigma_points(np.zeros(3), np.eye(2))
    with pytest.raises(ValueError, match='cov'):
        points.sigma_points(np.zeros(2), np.eye(3))
    with pytest.raises(ValueError, match='cov is not positive definite'):
        points.sigma_points(np.zeros(2), np.array([[1.0, 2.0], [2.0, 1.0]]))
