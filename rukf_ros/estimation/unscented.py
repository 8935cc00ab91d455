"""Statistical linear regression (SLR) of a function with respect to Gaussians, by the unscented transform.

The SLR of ``g`` with respect to ``N(m, P)`` is the affine fit ``g(x) ~ A x + b + e``, ``e ~ N(0, Lambda)``,
that the sigma points of ``N(m, P)`` give: ``z = E[g]`` (weighted mean of the images), ``C = cov(x, g)``,
``A = C^T P^{-1}``, ``b = z - A m``, ``Lambda = cov(g) - A P A^T``. Exact (Lambda = 0) for an affine ``g``.

The scaled sigma points ``m``, ``m +/- s L e_i`` (``P = L L^T``, ``s^2 = n + lambda``, weights ``1 / (2 s^2)``
for the 2n outer points) make both regression terms closed-form in the images ``X``:
``C = L D^T / (2s)`` with ``D = [X_{+i} - X_{-i}]`` (d, n), so ``A = D L^{-1} / (2s)`` (one triangular solve,
no inverse of P), and ``Lambda = wc_0 e_0 e_0^T + (1/s^2) sum_i a_i a_i^T`` with ``e_0 = X_0 - z`` and
``a_i = (X_{+i} + X_{-i}) / 2 - z``: a sum of outer products, symmetric and, when ``wc_0 >= 0``, positive
semi-definite by construction (no cancellation of ``cov(g)`` against ``A P A^T``). When ``wc_0 < 0`` (some
alpha/beta choices) the result is floored at 0 in its eigenvalues.
"""
from typing import NamedTuple

import numpy as np
from scipy.linalg import lapack

from .sigma_points import MerweScaledSigmaPoints


class Regression(NamedTuple):
    """SLRs of a stack of K Gaussians: ``slope`` A (K, d, n), ``mean`` z = E[g] (K, d), ``residual_cov``
    Lambda (K, d, d). The offset is ``b = z - A m``."""

    slope: np.ndarray
    mean: np.ndarray
    residual_cov: np.ndarray


def statistical_linear_regression(images: np.ndarray, block_factor: np.ndarray,
                                  points: MerweScaledSigmaPoints) -> Regression:
    """SLR of ``g`` w.r.t. K Gaussians ``N(m_k, L_k L_k^T)`` from the images of their sigma points.

    ``images`` (K, d, 2n+1): ``g`` of the sigma points ``m_k + points.spread(L_k)``; ``block_factor``
    (Kn, Kn): ``blockdiag(L_1 .. L_K)``, the lower Cholesky factors (one triangular solve serves all K).
    """
    K, d, _ = images.shape
    n = points.n
    mean = images @ points.wm                                              # z, (K, d)
    plus, minus = images[:, :, 1:n + 1], images[:, :, n + 1:]
    differences = plus - minus                                             # D, (K, d, n)
    # A_k^T = L_k^-T D_k^T / (2s): all K at once on the block-diagonal factor (rows k n .. (k+1) n).
    rhs = np.ascontiguousarray(differences.transpose(0, 2, 1)).reshape(K * n, d)
    slope_t, _ = lapack.dtrtrs(block_factor, rhs, lower=1, trans=1)
    slope = (slope_t.reshape(K, n, d) * (0.5 / points.scale)).transpose(0, 2, 1)   # (K, d, n)
    centre = images[:, :, 0] - mean                                        # e_0, (K, d)
    half_sums = 0.5 * (plus + minus) - mean[:, :, None]                    # a_i, (K, d, n)
    residual = half_sums @ half_sums.transpose(0, 2, 1) * (1.0 / points.scale ** 2)
    wc0 = float(points.wc[0])
    residual += wc0 * (centre[:, :, None] * centre[:, None, :])
    if wc0 < 0.0:
        eigenvalues, eigenvectors = np.linalg.eigh(residual)
        residual = (eigenvectors * np.maximum(eigenvalues, 0.0)[:, None, :]) @ eigenvectors.transpose(0, 2, 1)
    return Regression(slope, mean, residual)
