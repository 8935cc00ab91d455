"""The compiled estimation core: the UKF, the paper's RUKF and the iterated window UKF on the motor model, with
their steps compiled by numba (``@njit(cache=True)``), and the choice between them and the numpy reference.

The numpy classes of ``rukf_ros.estimation`` are the readable reference and the specification; the classes here
subclass them and replace only the arithmetic of a step on the motor model (``filters.py``), so the two agree to
rounding (the tests hold them to 1e-10). ``backend='compiled'`` (the default everywhere) uses them where numba
is importable; ``'reference'`` the numpy classes. Without numba the compiled backend falls back to the
reference and says so once (``warnings``/logging).

Compilation: the kernels are cached on disk (numba's cache, beside these modules or, where that is not
writable, in numba's user cache; ``NUMBA_CACHE_DIR`` overrides). :func:`warm_up` compiles (or loads) every
kernel with the argument types the estimators use and reports how long it took; the set-up script runs it once
so that the first node start or experiment does not.
"""
import logging
import time

_LOG = logging.getLogger('rukf_ros.compiled')

BACKENDS = ('compiled', 'reference')

_numba_error = None
try:  # numba is a declared dependency; without it everything still runs on the reference path
    import numba  # noqa: F401
except ImportError as error:  # pragma: no cover - exercised by a subprocess test with numba hidden
    _numba_error = error
_warned = False


def available() -> bool:
    """Whether numba can be imported (the compiled backend then runs compiled)."""
    return _numba_error is None


def unavailable_reason() -> str:
    return '' if _numba_error is None else f'numba cannot be imported ({_numba_error})'


def filter_classes(backend: str = 'compiled') -> dict:
    """``{'ukf': class, 'rukf': class, 'irukf': class}`` for ``backend`` ('compiled' or 'reference'). The compiled
    backend without numba gives the reference classes and warns once."""
    global _warned
    if backend not in BACKENDS:
        raise ValueError(f'backend must be one of {BACKENDS}, got {backend!r}')
    if backend == 'compiled' and available():
        from .filters import CompiledIteratedUKF, CompiledRUKF, CompiledUKF
        return {'ukf': CompiledUKF, 'rukf': CompiledRUKF, 'irukf': CompiledIteratedUKF}
    if backend == 'compiled' and not _warned:
        _warned = True
        _LOG.warning('rukf_ros: %s; the estimators run on the numpy reference path (slower, same results)',
                     unavailable_reason())
    from rukf_ros.estimation import IteratedWindowUKF, RecedingHorizonUKF, UnscentedKalmanFilter
    return {'ukf': UnscentedKalmanFilter, 'rukf': RecedingHorizonUKF, 'irukf': IteratedWindowUKF}


def compiled_kernels():
    """The compiled kernels (numba dispatchers), for cache inspection."""
    from . import algebra, kernels, motor_field
    return [kernels.ukf_step, kernels.rukf_step, kernels.irukf_step, motor_field.propagate, algebra.cholesky_into]


def needs_compiling() -> bool:
    """Whether a kernel has no compiled code in this process yet (``warm_up`` would compile or load it)."""
    return available() and any(not kernel.signatures for kernel in compiled_kernels())


def warm_up() -> float:
    """Compile (or load from the cache) every kernel the estimators use, by a few steps of each filter in both
    state layouts, with and without bounds. Returns the seconds it took (0 without numba)."""
    if not available():
        return 0.0
    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
    start = time.perf_counter()
    for estimator in ('ukf', 'rukf', 'irukf'):
        for extra in ({}, {'estimate_omega_s': True, 'constrain_alpha': True}):
            est = FrictionEstimator(FrictionEstimatorConfig(estimator=estimator, backend='compiled', **extra))
            for k in range(6):
                est.step(1e-3 * k, 1e-4 * k, 0.4)
            est.step(1e-3 * 6 + 2e-3, 6e-4, 0.4)       # an interval off the nominal one: a per-step Q
    return time.perf_counter() - start
