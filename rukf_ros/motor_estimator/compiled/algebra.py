"""Small dense linear algebra for the compiled filters: Cholesky with the reference's repair, triangular solves,
the statistical linear regression. Loops over fixed small sizes (n = 4..6, windows of a few blocks), no
Python objects, so numba compiles them to plain machine code.

Each function computes what its reference counterpart computes (``rukf_ros.estimation.linalg`` and
``unscented``), in the same order where a discrete decision depends on it; only the rounding of sums differs
(LAPACK's blocked kernels against these loops), so the compiled filters agree with the reference to ~1e-14.

Status codes shared by every kernel (``OK`` .. ``GATED``), mapped to the reference's exceptions by
``filters.py``.
"""
import math

import numpy as np
from numba import njit

OK = 0
STATE_NOT_FINITE = 1          # a sigma point is NaN/Inf (the process model refuses it)
IMAGE_NOT_FINITE = 2          # the process model returned NaN/Inf
COVARIANCE_NOT_FINITE = 3     # a covariance to repair is not finite
GATED = 4                     # the NIS exceeded the gate
MEAN_NOT_FINITE = 5           # the updated mean is NaN/Inf

# The reference's repair constants (rukf_ros.estimation.linalg).
_REPAIR_RELATIVE_FLOOR = 1e-12
_REPAIR_GROWTH = 100.0
_REPAIR_ATTEMPTS = 8


@njit(cache=True)
def cholesky_into(a, out):
    """Lower Cholesky factor of ``a`` (d, d) into ``out`` (d, d), reading the lower triangle only (as LAPACK's
    dpotrf with lower=1); returns False where a leading minor is not positive (``out`` is then garbage)."""
    d = a.shape[0]
    for j in range(d):
        for i in range(j):
            out[i, j] = 0.0
        s = a[j, j]
        for k in range(j):
            s -= out[j, k] * out[j, k]
        if not s > 0.0:
            return False
        root = math.sqrt(s)
        out[j, j] = root
        for i in range(j + 1, d):
            t = a[i, j]
            for k in range(j):
                t -= out[i, k] * out[j, k]
            out[i, j] = t / root
    return True


@njit(cache=True)
def repair_into(a, reference_variance, used, factor):
    """The reference's ``repair_covariance``: eigenvalues of (a + a^T) / 2 floored at 1e-12 x max(largest
    |eigenvalue|, reference_variance), the floor grown 100-fold while the factorisation still fails. Writes the
    repaired matrix into ``used`` and its factor into ``factor``; returns a status (``COVARIANCE_NOT_FINITE`` for a
    matrix with NaN/Inf)."""
    d = a.shape[0]
    for i in range(d):
        for j in range(d):
            if not math.isfinite(a[i, j]):
                return COVARIANCE_NOT_FINITE
    sym = 0.5 * (a + a.T)
    eigenvalues, eigenvectors = np.linalg.eigh(sym)
    largest = 0.0
    for value in eigenvalues:
        largest = max(largest, abs(value))
    floor = _REPAIR_RELATIVE_FLOOR * max(largest, reference_variance, 1e-300)
    for _ in range(_REPAIR_ATTEMPTS):
        scaled = eigenvectors * np.maximum(eigenvalues, floor)
        repaired = scaled @ eigenvectors.T
        for i in range(d):
            for j in range(d):
                used[i, j] = 0.5 * (repaired[i, j] + repaired[j, i])
        if cholesky_into(used, factor):
            return OK
        floor *= _REPAIR_GROWTH
    for i in range(d):
        for j in range(d):
            used[i, j] = 0.0
            factor[i, j] = 0.0
        used[i, i] = max(sym[i, i], floor)
        factor[i, i] = math.sqrt(used[i, i])
    return OK


@njit(cache=True)
def factor_or_repair(a, reference_variance, factor, counter):
    """Factor ``a`` into ``factor``; if it is not positive definite, repair it (``a`` is overwritten with the
    repaired matrix, as the reference then uses the repaired one) and count the repair in ``counter[0]``."""
    if cholesky_into(a, factor):
        return OK
    counter[0] += 1
    used = np.empty_like(a)
    status = repair_into(a, reference_variance, used, factor)
    a[:, :] = used
    return status


@njit(cache=True)
def publishable(mean, cov, reference_variance, counter):
    """The reference's ``_publishable``: a non-finite mean refuses the step; ``cov`` (symmetric) is factored and, if
    not positive definite, repaired in place and counted. Returns a status."""
    for value in mean:
        if not math.isfinite(value):
            return MEAN_NOT_FINITE
    factor = np.empty_like(cov)
    return factor_or_repair(cov, reference_variance, factor, counter)


@njit(cache=True)
def solve_lower_into(factor, rhs):
    """Solve ``L X = rhs`` in place for lower-triangular ``L`` (d, d); ``rhs`` (d, k)."""
    d = factor.shape[0]
    k = rhs.shape[1]
    for c in range(k):
        for i in range(d):
            t = rhs[i, c]
            for j in range(i):
                t -= factor[i, j] * rhs[j, c]
            rhs[i, c] = t / factor[i, i]


@njit(cache=True)
def solve_upper_transposed_into(factor, rhs):
    """Solve ``L^T X = rhs`` in place for lower-triangular ``L`` (d, d); ``rhs`` (d, k)."""
    d = factor.shape[0]
    k = rhs.shape[1]
    for c in range(k):
        for i in range(d - 1, -1, -1):
            t = rhs[i, c]
            for j in range(i + 1, d):
                t -= factor[j, i] * rhs[j, c]
            rhs[i, c] = t / factor[i, i]


@njit(cache=True)
def sigma_points(mean, factor, scale):
    """``mean[:, None] + scale [0, L, -L]`` (n, 2n + 1): the scaled sigma points of N(mean, L L^T)."""
    n = mean.shape[0]
    out = np.empty((n, 2 * n + 1))
    for r in range(n):
        out[r, 0] = mean[r]
        for i in range(n):
            spread = factor[r, i] * scale
            out[r, 1 + i] = mean[r] + spread
            out[r, 1 + n + i] = mean[r] + (-spread)
    return out


@njit(cache=True)
def weighted_moments(images, wm, wc, process_cov):
    """Mean ``images @ wm`` (n,) and covariance ``(dev * wc) @ dev^T + process_cov`` (n, n) of sigma-point
    images (n, m)."""
    n, m = images.shape
    mean = np.zeros(n)
    for r in range(n):
        t = 0.0
        for c in range(m):
            t += images[r, c] * wm[c]
        mean[r] = t
    dev = np.empty((n, m))
    for r in range(n):
        for c in range(m):
            dev[r, c] = images[r, c] - mean[r]
    cov = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            t = 0.0
            for c in range(m):
                t += dev[i, c] * wc[c] * dev[j, c]
            cov[i, j] = t + process_cov[i, j]
    return mean, cov


@njit(cache=True)
def regression_slope(images, factor, scale):
    """The slope A (d, n) = D L^-1 / (2 s) of :func:`regression` alone."""
    d = images.shape[0]
    n = factor.shape[0]
    slope_t = np.empty((n, d))
    for i in range(n):
        for r in range(d):
            slope_t[i, r] = images[r, 1 + i] - images[r, 1 + n + i]
    solve_upper_transposed_into(factor, slope_t)
    half = 0.5 / scale
    slope = np.empty((d, n))
    for r in range(d):
        for i in range(n):
            slope[r, i] = slope_t[i, r] * half
    return slope


@njit(cache=True)
def regression(images, factor, scale, wm, wc0):
    """Statistical linear regression of the images (d, 2n + 1) of the sigma points of N(m, L L^T), as
    ``rukf_ros.estimation.unscented``: slope A (d, n) = D L^-1 / (2 s), mean z (d,), residual covariance Lambda
    (d, d) = a a^T / s^2 + wc0 e0 e0^T (eigenvalues floored at 0 when wc0 < 0)."""
    d = images.shape[0]
    n = factor.shape[0]
    mean = np.zeros(d)
    for r in range(d):
        t = 0.0
        for c in range(2 * n + 1):
            t += images[r, c] * wm[c]
        mean[r] = t
    slope = regression_slope(images, factor, scale)                      # A^T = L^-T D^T / (2s)
    half_sums = np.empty((d, n))
    for r in range(d):
        for i in range(n):
            half_sums[r, i] = 0.5 * (images[r, 1 + i] + images[r, 1 + n + i]) - mean[r]
    inv_s2 = 1.0 / scale ** 2
    residual = np.empty((d, d))
    for a in range(d):
        ca = images[a, 0] - mean[a]
        for b in range(d):
            t = 0.0
            for i in range(n):
                t += half_sums[a, i] * half_sums[b, i]
            residual[a, b] = t * inv_s2 + wc0 * (ca * (images[b, 0] - mean[b]))
    if wc0 < 0.0:
        eigenvalues, eigenvectors = np.linalg.eigh(residual)
        residual = (eigenvectors * np.maximum(eigenvalues, 0.0)) @ eigenvectors.T
    return slope, mean, residual


# Small products as loops: numba's ``@`` calls BLAS, whose set-up costs more than these 5x5 .. 30x30 products.
@njit(cache=True)
def matmul(a, b):
    """``a @ b`` for a (r, k), b (k, c)."""
    r, k = a.shape
    c = b.shape[1]
    out = np.zeros((r, c))
    for i in range(r):
        for q in range(k):
            aiq = a[i, q]
            for j in range(c):
                out[i, j] += aiq * b[q, j]
    return out


@njit(cache=True)
def matmul_transposed(a, b):
    """``a @ b.T`` for a (r, k), b (c, k)."""
    r, k = a.shape
    c = b.shape[0]
    out = np.empty((r, c))
    for i in range(r):
        for j in range(c):
            t = 0.0
            for q in range(k):
                t += a[i, q] * b[j, q]
            out[i, j] = t
    return out


@njit(cache=True)
def matvec(a, x):
    """``a @ x`` for a (r, k), x (k,)."""
    r, k = a.shape
    out = np.empty(r)
    for i in range(r):
        t = 0.0
        for q in range(k):
            t += a[i, q] * x[q]
        out[i] = t
    return out


@njit(cache=True)
def minus_gram(base, g):
    """``base - g.T @ g`` for base (k, k), g (L, k): a covariance less what a measurement explains."""
    length, k = g.shape
    out = np.empty((k, k))
    for i in range(k):
        for j in range(k):
            t = 0.0
            for a in range(length):
                t += g[a, i] * g[a, j]
            out[i, j] = base[i, j] - t
    return out
