"""Unscented estimation: sigma points, statistical linear regression, the UKF and two receding-horizon UKFs.

Pure numpy/scipy (no ROS). Models are callables vectorised over columns: ``fx(X (n, m), u) -> (n, m)``,
``hx(X (n, m)) -> (p, m)``; a linear measurement may be given instead as ``measurement_matrix=H`` (p, n)
(closed-form measurement update, identical to the unscented one up to rounding).

* ``UnscentedKalmanFilter``  the UKF;
* ``RecedingHorizonUKF``     the paper's RUKF: window k restarts from the filtered estimate of k - h
  (h interleaved recursions);
* ``IteratedWindowUKF``      one chain, the window used to relinearise (iterated posterior linearisation
  smoothing over a sliding window); M = 1 is the UKF.
"""
from .blas_threads import limit_blas_threads
from .gaussian import FilterResult, GaussianEstimate, WindowEstimate
from .iterated_window_ukf import IteratedWindowUKF
from .rukf import RecedingHorizonUKF
from .sigma_points import MerweScaledSigmaPoints
from .ukf import UnscentedKalmanFilter
from .unscented import Regression, statistical_linear_regression

__all__ = [
    'FilterResult',
    'GaussianEstimate',
    'IteratedWindowUKF',
    'MerweScaledSigmaPoints',
    'RecedingHorizonUKF',
    'Regression',
    'UnscentedKalmanFilter',
    'WindowEstimate',
    'limit_blas_threads',
    'statistical_linear_regression',
]
