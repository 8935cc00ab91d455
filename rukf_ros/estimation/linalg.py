"""Small dense linear algebra for the filters: Cholesky with repair, triangular solves, symmetrising.

The hot paths call LAPACK directly (``dpotrf``/``dtrtrs``): for the 5x5 .. 80x80 matrices
of the filters the argument checking of ``scipy.linalg``/``numpy.linalg`` costs more than the
factorisation itself.
"""
import numpy as np
from scipy.linalg import lapack

# Relative eigenvalue floor of a repaired covariance, and how much it grows per failed retry.
REPAIR_RELATIVE_FLOOR = 1e-12
_REPAIR_GROWTH = 100.0
_REPAIR_ATTEMPTS = 8


class NonFiniteEstimate(FloatingPointError, ValueError):
    """A step's covariance (or mean) became NaN/Inf: nothing sensible to repair, so the step is refused and
    the filter's state is unchanged. A ``ValueError`` like every refused step (and a ``FloatingPointError``)."""


def symmetrise(matrix: np.ndarray) -> np.ndarray:
    """(A + A^T) / 2, shape (d, d): removes the asymmetry that round-off adds to covariances."""
    return 0.5 * (matrix + matrix.T)


def cholesky_lower(matrix: np.ndarray) -> tuple[np.ndarray, bool]:
    """Lower Cholesky factor ``L`` (d, d) with ``L L^T = matrix``, and whether it succeeded."""
    factor, info = lapack.dpotrf(matrix, lower=1, clean=1)
    return factor, info == 0


def repair_covariance(matrix: np.ndarray, reference_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-in-spirit positive definite matrix and its lower Cholesky factor, both (d, d).

    Eigenvalues below ``floor = 1e-12 * max(largest |eigenvalue|, reference_scale)`` are raised to
    the floor (the floor grows if round-off still defeats the factorisation). ``reference_scale``
    (a typical variance, e.g. mean(diag(P0))) keeps an all-zero matrix from getting a zero floor.
    Raises ``NonFiniteEstimate`` (a ``FloatingPointError``) if the matrix is not finite (nothing to repair).
    """
    if not np.isfinite(matrix).all():
        raise NonFiniteEstimate('covariance is not finite; it cannot be repaired')
    sym = symmetrise(matrix)
    eigenvalues, eigenvectors = np.linalg.eigh(sym)
    floor = REPAIR_RELATIVE_FLOOR * max(float(np.abs(eigenvalues).max(initial=0.0)), reference_scale, 1e-300)
    for _ in range(_REPAIR_ATTEMPTS):
        repaired = symmetrise((eigenvectors * np.maximum(eigenvalues, floor)) @ eigenvectors.T)
        factor, ok = cholesky_lower(repaired)
        if ok:
            return repaired, factor
        floor *= _REPAIR_GROWTH
    # Unreachable in practice (a diagonal of `floor` always factorises); kept as a last resort.
    repaired = np.diag(np.maximum(np.diagonal(sym), floor))
    return repaired, np.sqrt(repaired)


def solve_lower(factor: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve ``L X = rhs`` for lower-triangular ``L`` (d, d); ``rhs`` (d,) or (d, k)."""
    solution, _ = lapack.dtrtrs(factor, rhs, lower=1)
    return solution
