"""Argument checks shared by the filters. Every failure is a ``ValueError`` that names the argument."""
import math
import numbers

import numpy as np
from scipy.linalg import lapack

# Relative tolerance of the symmetry check of covariance arguments.
SYMMETRY_RTOL = 1e-9


def all_finite(array: np.ndarray) -> bool:
    """Whether every entry of the float array is finite, in one BLAS call (the filters' hot-path check).

    ``x . x`` is NaN/Inf iff some entry is NaN/Inf -- or the sum of squares overflows (|x| > ~1e154),
    which the exact elementwise test then settles. ~3x cheaper than ``np.isfinite(x).all()`` on the
    filters' small arrays.
    """
    if array.dtype.kind == 'f' and math.isfinite(np.vdot(array, array)):
        return True
    return bool(np.isfinite(array).all())


def finite_vector(name: str, value, size: int | None = None) -> np.ndarray:
    """``value`` as a finite float vector (size,); a scalar is accepted when size == 1."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a numeric vector, got {type(value).__name__}') from None
    if array.ndim == 0 and size in (None, 1):
        array = array.reshape(1)
    if array.ndim != 1 or (size is not None and array.shape[0] != size) or array.shape[0] == 0:
        want = f'({size},)' if size is not None else '(d,) with d >= 1'
        raise ValueError(f'{name} must have shape {want}, got {array.shape}')
    if not np.isfinite(array).all():
        raise ValueError(f'{name} contains NaN or Inf')
    return array


def covariance(name: str, value, size: int, definite: bool = True, size_from: str = '') -> np.ndarray:
    """``value`` as a symmetric (size, size) float matrix, positive definite (or semi-definite).

    Symmetric within ``SYMMETRY_RTOL`` relative to its largest entry; returned symmetrised.
    ``size_from`` names the argument that fixed ``size`` (for the error message).
    """
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a numeric matrix, got {type(value).__name__}') from None
    if array.ndim == 0 and size == 1:
        array = array.reshape(1, 1)
    if array.shape != (size, size):
        origin = f' to match {size_from}' if size_from else ''
        raise ValueError(f'{name} must have shape ({size}, {size}){origin}, got {array.shape}')
    if not np.isfinite(array).all():
        raise ValueError(f'{name} contains NaN or Inf')
    scale = float(np.abs(array).max(initial=0.0))
    if np.abs(array - array.T).max(initial=0.0) > SYMMETRY_RTOL * max(scale, 1e-300):
        raise ValueError(f'{name} is not symmetric')
    array = 0.5 * (array + array.T)
    eigenvalues = np.linalg.eigvalsh(array)
    if definite and eigenvalues[0] <= 0.0:
        raise ValueError(f'{name} is not positive definite (smallest eigenvalue {eigenvalues[0]:.3g})')
    if not definite and eigenvalues[0] < -SYMMETRY_RTOL * max(scale, 1e-300):
        raise ValueError(f'{name} is not positive semi-definite (smallest eigenvalue {eigenvalues[0]:.3g})')
    return array


def matrix(name: str, value, shape: tuple[int, int], size_from: str = '') -> np.ndarray:
    """``value`` as a finite float matrix of ``shape`` (a read-only copy); ``size_from`` explains the shape."""
    try:
        array = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a numeric matrix, got {type(value).__name__}') from None
    if array.shape != tuple(shape):
        origin = f' ({size_from})' if size_from else ''
        raise ValueError(f'{name} must have shape {tuple(shape)}{origin}, got {array.shape}')
    if not np.isfinite(array).all():
        raise ValueError(f'{name} contains NaN or Inf')
    array.flags.writeable = False
    return array


def step_covariance(name: str, value, size: int) -> np.ndarray:
    """Hot-path check of a per-step covariance, to the constructor's rule: shape, finite, symmetric, positive
    semi-definite (smallest eigenvalue >= -1e-9 x the largest entry, as ``covariance(definite=False)``).

    Cheap first: a Cholesky factorisation of ``value`` + 1e-9 x (largest entry) I, which succeeds for every
    matrix the rule accepts but those at its edge; only when it fails are the eigenvalues computed, to decide
    and to name the smallest. Returns ``value`` as a float array (not copied).
    """
    array = np.asarray(value, dtype=float)
    if array.shape != (size, size):
        raise ValueError(f'{name} must have shape ({size}, {size}), got {array.shape}')
    if not np.isfinite(array).all():
        raise ValueError(f'{name} contains NaN or Inf')
    scale = float(np.abs(array).max())
    tolerance = SYMMETRY_RTOL * max(scale, 1e-300)
    if np.abs(array - array.T).max() > tolerance:
        raise ValueError(f'{name} is not symmetric')
    shifted = array.copy()
    shifted.flat[::size + 1] += tolerance
    _, info = lapack.dpotrf(shifted, lower=1, clean=0, overwrite_a=1)
    if info != 0:
        smallest = float(np.linalg.eigvalsh(0.5 * (array + array.T))[0])
        if smallest < -tolerance:
            raise ValueError(f'{name} is not positive semi-definite (smallest eigenvalue {smallest:.3g})')
    return array


def finite_input(name: str, value, shape: tuple | None = None) -> None:
    """Check an opaque control input: if it is numeric it must be finite (and of ``shape`` if given).

    ``None`` and non-numeric objects pass (the filter forwards ``u`` to ``fx`` as given).
    """
    if value is None:
        if shape is not None:
            raise ValueError(f'{name} is required (shape {shape})')
        return
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise ValueError(f'{name} contains NaN or Inf')
        if shape is not None and shape != ():
            raise ValueError(f'{name} must have shape {shape}, got ()')
        return
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        if shape is not None:
            raise ValueError(f'{name} must be numeric with shape {shape}') from None
        return  # opaque, non-numeric input: the model's business
    if not np.isfinite(array).all():
        raise ValueError(f'{name} contains NaN or Inf')
    if shape is not None and array.shape != tuple(shape):
        raise ValueError(f'{name} must have shape {tuple(shape)}, got {array.shape}')


def finite_real(name: str, value, minimum: float | None = None, strict: bool = False) -> float:
    """``value`` as a finite float, optionally ``> minimum`` (strict) or ``>= minimum``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f'{name} must be a finite number, got {value!r}')
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise ValueError(f'{name} must be {">" if strict else ">="} {minimum}, got {value!r}')
    return float(value)


def positive_int(name: str, value, minimum: int = 1) -> int:
    """``value`` as an int >= minimum."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f'{name} must be an integer >= {minimum}, got {value!r}')
    return int(value)
