"""Limit the thread count of the OpenBLAS libraries loaded in this process.

The filters work on 5x5 .. 80x80 matrices at 1 kHz. OpenBLAS threads even tiny triangular solves; on a
busy machine (ROS executors, other processes) waking those threads costs 10-1000x the arithmetic. Call
``limit_blas_threads(1)`` once at program start (the benchmarks, nodes and experiment runners should), or
set ``OPENBLAS_NUM_THREADS=1`` before numpy is imported. Nothing in this package calls it implicitly: it
changes the whole process.
"""
import ctypes

# numpy and scipy wheels each bundle a renamed OpenBLAS; a system OpenBLAS keeps the plain name.
_SETTERS = ('openblas_set_num_threads', 'scipy_openblas_set_num_threads', 'scipy_openblas_set_num_threads64_')


def _loaded_openblas_paths() -> list[str]:
    try:
        with open('/proc/self/maps', encoding='utf-8') as maps:
            paths = {line.split()[-1] for line in maps if 'openblas' in line.lower() and '/' in line}
    except OSError:  # not Linux: nothing found, nothing changed
        return []
    return sorted(paths)


def limit_blas_threads(count: int = 1) -> int:
    """Set the thread count of every loaded OpenBLAS to ``count``; returns how many libraries were set.

    Import numpy and scipy.linalg first (they load the libraries). Returns 0 where unsupported.
    """
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f'count must be an integer >= 1, got {count!r}')
    import numpy  # noqa: F401  (loads numpy's OpenBLAS)
    import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS)
    adjusted = 0
    for path in _loaded_openblas_paths():
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _SETTERS:
            setter = getattr(library, name, None)
            if setter is not None:
                setter.argtypes = [ctypes.c_int]
                setter.restype = None
                setter(count)
                adjusted += 1
                break
    return adjusted
