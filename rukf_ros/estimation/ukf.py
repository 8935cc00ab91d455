"""The unscented Kalman filter (additive noise, scaled sigma points, paper eq. (17)).

Each step predicts through ``fx`` and then redraws sigma points of the prediction for ``hx``, so the
process noise ``Q`` enters the innovation covariance; this is the UKF the RUKF reduces to for h = 1.
"""
import numpy as np

from .filter_base import UnscentedFilterBase, feasible
from .gaussian import GaussianEstimate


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

    def step(self, y, u=None, Q=None) -> GaussianEstimate:
        """Consume the measurement ``y`` (p,) of the next sample; ``u`` drives the transition to it and
        ``Q`` (n, n), if given, replaces the constructor's Q for it (dQ is still added).

        Returns the filtered estimate; also sets ``last_innovation`` (p,) and ``last_nis``.
        Raises ``ValueError`` (state unchanged) on bad input or non-finite model output.
        """
        y = self._measurement(y)
        self._check_input(u)
        process_cov = self._process_cov(Q)
        points = self._points
        wm, wc = points.wm, points.wc

        # Time update.
        _, factor = self._factor(self._cov)
        sigma = self._mean[:, None] + points.spread(factor)
        bounds = self.bounds
        if bounds is not None:
            lower, upper = self._bound_columns
            np.minimum(np.maximum(sigma, lower, out=sigma), upper, out=sigma)   # clip onto the bounds
        images = self._propagate(sigma, u)
        mean_pred = images @ wm
        dev = images - mean_pred[:, None]
        cov_pred = (dev * wc) @ dev.T + process_cov  # LAPACK reads one triangle: no symmetrising here

        H = self._H
        if H is None:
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
        mean, cov, nis, innovation = self._gain_update(mean_pred, cov_pred, y, y_pred, cov_yx, cov_yy)
        cov = self._publishable(mean, 0.5 * (cov + cov.T))
        if bounds is not None and not feasible(mean, bounds):
            mean = self._project(mean, cov, bounds)
        self._commit(mean, cov, nis, innovation)
        return GaussianEstimate(self._mean, self._cov)
