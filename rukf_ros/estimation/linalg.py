"""Small dense linear algebra for the filters: Cholesky with repair, triangular solves, symmetrising, and the
block-diagonal form in which the filters factor a stack of covariances with one LAPACK call.

The hot paths call LAPACK directly (``dpotrf``/``dtrtrs``): for the 5x5 .. 80x80 matrices
of the filters the argument checking of ``scipy.linalg``/``numpy.linalg`` costs more than the
factorisation itself.
"""
from collections.abc import Callable
from typing import NamedTuple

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


def block_view(matrix: np.ndarray, count: int, size: int, row_offset: int = 0) -> np.ndarray:
    """View (count, size, size) of the blocks (row_offset + i size, i size), i < count, of a C-contiguous 2-D
    ``matrix``: its diagonal blocks for ``row_offset`` 0, the blocks just below them for ``row_offset = size``.
    Writing the view writes the matrix."""
    row, column = matrix.strides
    return np.ndarray((count, size, size), dtype=matrix.dtype, buffer=matrix, offset=row_offset * row,
                      strides=(size * (row + column), row, column))


def block_diagonal(blocks: np.ndarray) -> np.ndarray:
    """blockdiag(blocks) (K n, K n) of a stack ``blocks`` (K, n, n), zero off the diagonal blocks."""
    count, size = blocks.shape[0], blocks.shape[1]
    matrix = np.zeros((count * size, count * size))
    block_view(matrix, count, size)[...] = blocks
    return matrix


class BlockFactor(NamedTuple):
    """:func:`block_cholesky`'s result: ``repaired`` (K, n, n) the blocks as used when one had to be repaired, else
    None; ``factors`` (K, n, n) their lower Cholesky factors; ``block_factor`` (K n, K n) = blockdiag(factors)."""

    repaired: np.ndarray | None
    factors: np.ndarray
    block_factor: np.ndarray


def block_cholesky(matrix: np.ndarray, count: int, size: int,
                   factor_block: Callable[[np.ndarray], tuple]) -> BlockFactor:
    """Lower Cholesky factors of the ``count`` diagonal blocks (size, size) of the block-diagonal ``matrix`` in ONE
    LAPACK call: the factor of a block-diagonal matrix is the block diagonal of the blocks' factors (its zeros stay
    exact), which also gives a triangular solve for all blocks at once. ``matrix`` is read, not written.

    When a block is not positive definite, every block is factored on its own by ``factor_block(cov) -> (cov_used,
    factor)`` (the filter's repairing and counting factorisation), and ``repaired`` holds the blocks as used.
    """
    block_factor, info = lapack.dpotrf(matrix, lower=1, clean=1)   # a fresh array
    if info == 0:
        return BlockFactor(None, block_view(block_factor, count, size), block_factor)
    repaired = block_view(matrix, count, size).copy()
    factors = np.empty_like(repaired)
    for c in range(count):
        repaired[c], factors[c] = factor_block(repaired[c])
    block_factor = np.zeros_like(matrix)
    block_view(block_factor, count, size)[...] = factors
    return BlockFactor(repaired, factors, block_factor)
