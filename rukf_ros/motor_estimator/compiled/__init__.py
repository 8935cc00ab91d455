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
from typing import NamedTuple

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
    """Why the compiled backend runs on the reference path ('' when numba is there)."""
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


class WarmUp(NamedTuple):
    """What :func:`warm_up_report` did: ``seconds`` it took, and how many kernels it ``compiled`` (not found in the
    cache) and ``loaded`` (from the cache)."""

    seconds: float
    compiled: int
    loaded: int


def warm_up_report(estimators=('ukf', 'rukf', 'irukf')) -> WarmUp:
    """:func:`warm_up` of ``estimators``, with the cache statistics of numba's dispatchers."""
    if not available():
        return WarmUp(0.0, 0, 0)
    before = _cache_counts()
    seconds = warm_up(estimators)
    after = _cache_counts()
    return WarmUp(seconds, after[1] - before[1], after[0] - before[0])


def _cache_counts():
    """(cache hits, cache misses) summed over every compiled kernel of this package."""
    from numba.core.registry import CPUDispatcher

    from . import algebra, kernels, motor_field
    hits = misses = 0
    for module in (algebra, kernels, motor_field):
        for value in vars(module).values():
            if isinstance(value, CPUDispatcher):
                stats = value.stats
                hits += sum(stats.cache_hits.values())
                misses += sum(stats.cache_misses.values())
    return hits, misses


def warm_up(estimators=('ukf', 'rukf', 'irukf')) -> float:
    """Compile (or load from the cache) every kernel the estimators use, by a few steps of each filter in both
    state layouts, with and without bounds. Returns the seconds it took (0 without numba)."""
    if not available():
        return 0.0
    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
    start = time.perf_counter()
    for estimator in estimators:
        for extra in ({}, {'estimate_omega_s': True, 'constrain_alpha': True}):
            est = FrictionEstimator(FrictionEstimatorConfig(estimator=estimator, backend='compiled', **extra))
            for k in range(6):
                est.step(1e-3 * k, 1e-4 * k, 0.4)
            est.step(1e-3 * 6 + 2e-3, 6e-4, 0.4)       # an interval off the nominal one: a per-step Q
    return time.perf_counter() - start
