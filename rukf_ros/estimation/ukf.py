"""The unscented Kalman filter (additive noise, scaled sigma points, paper eq. (17)).

Each step predicts through ``fx`` and then redraws sigma points of the prediction for ``hx``, so the
process noise ``Q`` enters the innovation covariance; this is the UKF the RUKF reduces to for h = 1.
"""
import numpy as np

from .filter_base import StepUpdate, UnscentedFilterBase, feasible


class UnscentedKalmanFilter(UnscentedFilterBase):
    """UKF for ``x[k] = fx(x[k-1], u) + v``, ``y[k] = hx(x[k]) + w`` (see ``filter_base``).

    Keywords: ``fx``, ``hx`` or ``measurement_matrix`` (exactly one; ``measurement_matrix`` H (p, n) is a
    linear measurement y = H x + w, closed-form update, identical to the unscented update up to rounding),
    ``Q`` (n, n), ``R`` (p, p), ``x0`` (n,), ``P0`` (n, n); optional ``alpha``,
    ``beta``, ``kappa`` (sigma-point scaling), ``dQ`` (extra process covariance added to every Q),
    ``u_shape`` (declared shape of a numeric ``u``, checked on every step), ``nis_gate`` (reject a
    measurement whose NIS exceeds it: ``ValueError`` naming ``y``, state unchanged), ``bounds`` (a
    ``Bounds`` of dimension n, or None).

    With ``bounds``: (1) the sigma points of the time update that lie outside the bounds are clipped onto them
    componentwise before ``fx`` (so ``fx`` is never evaluated where the physics cannot be, e.g. at a negative
    friction coefficient; the weights are kept, so the predicted moments are those of the clipped set);
    (2) after each measurement update the filtered mean is projected onto the bounds in the metric of the
    filtered covariance (``project_mean``), and the covariance is left as it is. The projected mean is the
    filter's state: the next step predicts from it.
    """

    def _step_impl(self, y, u, process_cov) -> StepUpdate:
        """The UKF's step: the time update through ``fx`` (sigma points clipped onto the bounds), then the
        measurement update on sigma points redrawn from the prediction (or the closed-form linear one)."""
        points = self._points
        wm, wc = points.wm, points.wc

        # Time update.
        _, factor = self._factor(self._cov)
        sigma = self._mean[:, None] + points.spread(factor)
        if self.bounds is not None:
            lower, upper = self._bound_columns
            np.minimum(np.maximum(sigma, lower, out=sigma), upper, out=sigma)   # clip onto the bounds
        images = self._propagate(sigma, u)
        mean_pred = images @ wm
        dev = images - mean_pred[:, None]
        cov_pred = (dev * wc) @ dev.T + process_cov  # LAPACK reads one triangle: no symmetrising here

        if self._H is None:
            # Measurement update on sigma points redrawn from the prediction.
            cov_pred, factor = self._factor(cov_pred)
            spread = points.spread(factor)
            obs = self._observe(mean_pred[:, None] + spread)
            y_pred = obs @ wm
            dev_y = obs - y_pred[:, None]
            dev_y_weighted = dev_y * wc
            cov_yx = dev_y_weighted @ spread.T                            # P_yx, (p, n)
            cov_yy = dev_y_weighted @ dev_y.T + self._R
        else:
            y_pred, cov_yx, cov_yy = self._linear_measurement(mean_pred, cov_pred)
        return StepUpdate(*self._gain_update(mean_pred, cov_pred, y, y_pred, cov_yx, cov_yy))

    def _constrained(self, mean, cov) -> np.ndarray:
        """With bounds, the filtered mean projected onto them in the metric of the publishable ``cov``."""
        bounds = self.bounds
        if bounds is not None and not feasible(mean, bounds):
            return self._project(mean, cov, bounds)
        return mean
