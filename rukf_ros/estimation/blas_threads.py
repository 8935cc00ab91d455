"""Limit the thread count of the BLAS libraries loaded in this process (through threadpoolctl).

The filters work on 5x5 .. 80x80 matrices at 1 kHz. OpenBLAS threads even tiny triangular solves; on a
busy machine (ROS executors, other processes) waking those threads costs 10-1000x the arithmetic. Call
``limit_blas_threads(1)`` once at program start (the benchmarks, nodes and experiment runners should), or
set ``OPENBLAS_NUM_THREADS=1`` before numpy is imported. Nothing in this package calls it implicitly: it
changes the whole process.
"""


def limit_blas_threads(count: int = 1) -> int:
    """Set the thread count of every loaded BLAS library to ``count``; returns how many libraries were set.

    numpy and scipy.linalg are imported first, so their bundled OpenBLAS builds are among them.
    """
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f'count must be an integer >= 1, got {count!r}')
    import numpy  # noqa: F401  (loads numpy's OpenBLAS)
    import scipy.linalg  # noqa: F401  (loads scipy's OpenBLAS)
    from threadpoolctl import threadpool_info, threadpool_limits
    threadpool_limits(limits=count, user_api='blas')
    return sum(1 for pool in threadpool_info() if pool.get('user_api') == 'blas')
