"""limit_blas_threads: every BLAS library numpy and scipy loaded runs on the requested thread count."""
import pytest
from threadpoolctl import threadpool_info

from rukf_ros.estimation.blas_threads import limit_blas_threads


def _blas_thread_counts():
    return [pool['num_threads'] for pool in threadpool_info() if pool.get('user_api') == 'blas']


def test_every_loaded_blas_gets_the_count():
    assert limit_blas_threads(2) >= 1
    assert set(_blas_thread_counts()) <= {1, 2}   # a one-core machine caps at 1
    assert limit_blas_threads(1) >= 1
    assert set(_blas_thread_counts()) == {1}


@pytest.mark.parametrize('count', [0, -1, 1.5, True, '1'])
def test_bad_count_is_refused(count):
    with pytest.raises(ValueError, match='count must be an integer >= 1'):
        limit_blas_threads(count)
