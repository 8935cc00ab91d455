"""The unscented transform: weighted mean and covariance of transformed sigma points.

Equivalent to the paper's matrix form (eq. 18): ``X W X^T`` with ``W = (I - wm 1^T) diag(wc) (I - wm 1^T)^T``
is the same as centring the points on their weighted mean first, which is what is computed here.
"""
import numpy as np


def unscented_transform(points: np.ndarray, wm: np.ndarray, wc: np.ndarray,
                        noise_cov: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mean (d,) and covariance (d, d) of the transformed sigma points ``points`` (d, m).

    ``wm``, ``wc`` (m,) are the mean and covariance weights; ``noise_cov`` (d, d), if given, is added
    to the covariance (additive noise).
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != np.shape(wm)[0] or np.shape(wc) != np.shape(wm):
        raise ValueError(f'points must have shape (d, {np.shape(wm)[0]}) matching wm and wc, got {points.shape}')
    mean = points @ wm
    deviations = points - mean[:, None]
    cov = (deviations * wc) @ deviations.T
    if noise_cov is not None:
        cov = cov + noise_cov
    return mean, 0.5 * (cov + cov.T)


def cross_covariance(points_a: np.ndarray, mean_a: np.ndarray, points_b: np.ndarray, mean_b: np.ndarray,
                     wc: np.ndarray) -> np.ndarray:
    """Weighted cross-covariance (da, db) of two sets of sigma points (da, m) and (db, m)."""
    return ((points_a - mean_a[:, None]) * wc) @ (points_b - mean_b[:, None]).T
