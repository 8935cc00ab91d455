"""Scaled (van der Merwe) sigma points and their weights, paper eq. (17).

``lambda = alpha^2 (n + kappa) - n``; the ``2n + 1`` points of ``N(mean, cov)`` are the columns
``mean``, ``mean + sqrt(n + lambda) L[:, i]``, ``mean - sqrt(n + lambda) L[:, i]`` with ``L`` the lower
Cholesky factor of ``cov``.
"""
import math

import numpy as np

from .linalg import cholesky_lower

_PATTERN_MAX_DIM = 30


class MerweScaledSigmaPoints:
    """Sigma-point set of dimension ``n``: ``.wm`` and ``.wc`` (2n+1,), ``.num_points`` = 2n+1."""

    def __init__(self, n: int, alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f'n must be a positive integer, got {n!r}')
        for name, value in (('alpha', alpha), ('beta', beta), ('kappa', kappa)):
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) or not math.isfinite(value):
                raise ValueError(f'{name} must be a finite number, got {value!r}')
        if alpha <= 0:
            raise ValueError(f'alpha must be > 0, got {alpha!r}')
        if n + kappa <= 0:
            raise ValueError(f'kappa must be > -n = {-n} so that n + lambda > 0, got {kappa!r}')
        self.n = int(n)
        self.alpha, self.beta, self.kappa = float(alpha), float(beta), float(kappa)
        self.lambda_ = self.alpha ** 2 * (self.n + self.kappa) - self.n
        c = self.n + self.lambda_
        self.scale = math.sqrt(c)
        self.num_points = 2 * self.n + 1
        self.wm = np.full(self.num_points, 0.5 / c)
        self.wc = self.wm.copy()
        self.wm[0] = self.lambda_ / c
        self.wc[0] = self.lambda_ / c + (1.0 - self.alpha ** 2 + self.beta)
        self.wm.flags.writeable = False
        self.wc.flags.writeable = False
        # spread = factor @ pattern is one BLAS call for small n; for large n the O(n^3) product loses
        # to filling the columns directly (crossover measured near n = 30).
        self._pattern = None
        if self.n <= _PATTERN_MAX_DIM:
            scaled_identity = self.scale * np.eye(self.n)
            self._pattern = np.hstack([np.zeros((self.n, 1)), scaled_identity, -scaled_identity])

    def sigma_points(self, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
        """Sigma points of ``N(mean (n,), cov (n, n))`` as columns, shape (n, 2n+1).

        Raises ``ValueError`` if ``cov`` is not positive definite or the shapes are wrong.
        """
        mean = np.asarray(mean, dtype=float)
        cov = np.asarray(cov, dtype=float)
        if mean.shape != (self.n,):
            raise ValueError(f'mean must have shape ({self.n},), got {mean.shape}')
        if cov.shape != (self.n, self.n):
            raise ValueError(f'cov must have shape ({self.n}, {self.n}), got {cov.shape}')
        factor, ok = cholesky_lower(cov)
        if not ok or not np.isfinite(factor).all():
            raise ValueError('cov is not positive definite')
        return self.from_factor(mean, factor)

    def from_factor(self, mean: np.ndarray, factor: np.ndarray) -> np.ndarray:
        """Sigma points from the mean (n,) and a square-root factor ``L`` (n, n) with ``L L^T = cov``.

        The filters' hot path: no checks. Returns (n, 2n+1).
        """
        return mean[:, None] + self.spread(factor)

    def spread(self, factor: np.ndarray) -> np.ndarray:
        """Deviations of the sigma points from their mean, ``sqrt(n + lambda) [0, L, -L]``, shape (n, 2n+1).

        ``factor`` may be a stack (..., n, n) of factors; the result is then (..., n, 2n+1).
        """
        if self._pattern is not None:
            return factor @ self._pattern
        scaled = self.scale * factor
        return np.concatenate((np.zeros(factor.shape[:-1] + (1,)), scaled, -scaled), axis=-1)
