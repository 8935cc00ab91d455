"""Unscented estimation: sigma points, the unscented transform, the UKF and the receding-horizon UKF.

Pure numpy/scipy (no ROS). Models are callables vectorised over columns: ``fx(X (n, m), u) -> (n, m)``,
``hx(X (n, m)) -> (p, m)``; a linear measurement may be given instead as ``measurement_matrix=H`` (p, n)
(closed-form measurement update, identical to the unscented one up to rounding).
"""
from .blas_threads import limit_blas_threads
from .gaussian import FilterResult, GaussianEstimate, WindowEstimate
from .rukf import RecedingHorizonUKF
from .sigma_points import MerweScaledSigmaPoints
from .ukf import UnscentedKalmanFilter
from .unscented import cross_covariance, unscented_transform

__all__ = [
    'FilterResult',
    'GaussianEstimate',
    'MerweScaledSigmaPoints',
    'RecedingHorizonUKF',
    'UnscentedKalmanFilter',
    'WindowEstimate',
    'cross_covariance',
    'limit_blas_threads',
    'unscented_transform',
]
