"""The receding-horizon unscented Kalman filter (RUKF) of Srang & Yamakita, as DESIGN.md section 2 states it.

At measurement k the window is x[s+1..k], s = max(0, k - h) (shorter windows at start-up). Its prior is
the *filtered* estimate (m[s|s], P[s|s]) this filter produced h steps earlier ((x0, P0) for s = 0). The
time update propagates N(m[i-1], S[i-1,i-1]) through fx one step at a time and obtains the
cross-covariances by statistical linear regression: with C = cov(x[i-1], x[i]) from the sigma points and
A = C^T S[i-1,i-1]^{-1}, S[j,i] = S[j,i-1] A^T. The measurement update is paper eq. (27) on the stacked
window with R^a = blockdiag(R), solved with the Cholesky factor of P_yy. The newest block is the filtered
estimate; all blocks are the fixed-lag smoothed window p(x[s+1..k] | y[1..k]).

Deviations from the paper's printed equations: eq. (24) forms the off-diagonal blocks from sigma sets drawn
independently at different steps, so they are not covariances (wrong even for a scalar linear model); the
regression chain above replaces eqs. (22)-(25). The window restarts from the filtered, not a smoothed,
estimate, which would count the window's measurements twice. With both, the RUKF equals the Kalman filter
and Rauch-Tung-Striebel smoother for linear-Gaussian models, and the UKF for h = 1.
"""
from collections import deque

import numpy as np

from . import validation
from .filter_base import UnscentedFilterBase
from .gaussian import GaussianEstimate, WindowEstimate
from .linalg import cholesky_solve, solve_lower
from .sigma_points import MerweScaledSigmaPoints


class RecedingHorizonUKF(UnscentedFilterBase):
    """RUKF with horizon ``h`` (window length) for ``x[k] = fx(x[k-1], u) + v``, ``y[k] = hx(x[k]) + w``.

    Keywords as ``UnscentedKalmanFilter`` plus ``horizon`` (int >= 1). ``window()`` gives the smoothed
    window after each step. Cost per step: h sigma-point propagations of dimension n, one joint
    measurement update of dimension nh (2nh + 1 sigma points, one ``hx`` call).
    """

    def __init__(self, *, fx, hx, Q, R, x0, P0, horizon=4, alpha=1.0, beta=2.0, kappa=0.0, dQ=None,
                 u_shape=None, nis_gate=None):
        self.horizon = validation.positive_int('horizon', horizon, 1)
        super().__init__(fx=fx, hx=hx, Q=Q, R=R, x0=x0, P0=P0, alpha=alpha, beta=beta, kappa=kappa, dQ=dQ,
                         u_shape=u_shape, nis_gate=nis_gate)
        n, p, h = self.n, self.p, self.horizon
        # Joint sigma sets, one per window length (weights depend on the dimension nL).
        self._joint_points = [MerweScaledSigmaPoints(n * length, self.alpha, self.beta, self.kappa)
                              for length in range(1, h + 1)]
        self._joint_R = np.kron(np.eye(h), self._R)
        # Scratch for the predicted window (written afresh every step).
        self._prior_mean = np.empty(n * h)
        self._prior_cov = np.empty((n * h, n * h))

    def _set_state(self, mean, cov) -> None:
        super()._set_state(mean, cov)
        h = self.horizon
        # Filtered estimates of samples max(0, k-h+1) .. k: the oldest is the next window's prior.
        self._history = deque([(self._mean, self._cov)], maxlen=h)
        # Inputs, process covariances and measurements of the samples in the window, oldest first.
        self._inputs = deque(maxlen=h)
        self._process_covs = deque(maxlen=h)
        self._measurements = np.zeros((h, self.p))
        self._length = 0
        self._window = WindowEstimate(np.empty((0, self.n)), np.empty((0, 0)))

    def window(self) -> WindowEstimate:
        """The window after the last step, oldest first: means (L, n) and joint covariance (nL, nL).

        L = min(k, h) after k steps (L = 0 before the first step). Read-only arrays.
        """
        return self._window

    def step(self, y, u=None, Q=None) -> GaussianEstimate:
        """Consume the measurement ``y`` (p,) of the next sample; ``u`` drives the transition to it and
        ``Q`` (n, n), if given, replaces the constructor's Q for it (dQ is still added). Both are kept
        for as long as the sample stays in the window.

        Returns the filtered estimate (newest window block); also sets ``last_innovation`` (p,) and
        ``last_nis``: the innovation of y given all earlier measurements and its normalised square.
        Raises ``ValueError`` (state unchanged) on bad input or non-finite model output.
        """
        y = self._measurement(y)
        self._check_input(u)
        process_cov = self._process_cov(Q)
        n, p, h = self.n, self.p, self.horizon
        length = min(self._length + 1, h)
        inputs = list(self._inputs)[-(length - 1):] if length > 1 else []
        inputs.append(u)
        process_covs = list(self._process_covs)[-(length - 1):] if length > 1 else []
        process_covs.append(process_cov)

        # Time update: regression chain from the filtered estimate h steps back.
        points = self._points
        wm, wc = points.wm, points.wc
        M = self._prior_mean[:n * length]
        S = self._prior_cov[:n * length, :n * length]
        mean, cov = self._history[0]
        for i in range(length):
            cov_used, factor = self._factor(cov)
            if cov_used is not cov and i > 0:  # repaired: the window keeps the matrix actually used
                S[(i - 1) * n:i * n, (i - 1) * n:i * n] = cov_used
            spread = points.spread(factor)
            images = self._propagate(mean[:, None] + spread, inputs[i])
            mean_next = images @ wm
            dev = images - mean_next[:, None]
            dev_weighted = dev * wc
            block = slice(i * n, (i + 1) * n)
            if i > 0:
                # C = cov(x[i-1], x[i]) from the sigma points; regression gain transposed A^T = S^-1 C.
                gain_t = cholesky_solve(factor, spread @ dev_weighted.T)
                cross = S[:i * n, (i - 1) * n:i * n] @ gain_t                  # S[j, i] for j < i
                S[:i * n, block] = cross
                S[block, :i * n] = cross.T
            # LAPACK reads one triangle, so the chain's blocks are symmetrised only at the end.
            cov = dev_weighted @ dev.T + process_covs[i]
            S[block, block] = cov
            M[block] = mean = mean_next

        # Measurement update of the whole window (paper eq. 27).
        joint = self._joint_points[length - 1]
        m = joint.num_points
        S, factor = self._factor(S)
        spread = joint.spread(factor)                                          # (nL, m)
        chi = M[:, None] + spread
        # One hx call for all blocks: (nL, m) -> (n, L m) -> hx -> (p, L m) -> (pL, m).
        stacked = chi.reshape(length, n, m).transpose(1, 0, 2).reshape(n, length * m)
        obs = self._observe(stacked).reshape(p, length, m).transpose(1, 0, 2).reshape(length * p, m)
        y_pred = obs @ joint.wm
        dev_y = obs - y_pred[:, None]
        dev_y_weighted = dev_y * joint.wc
        cov_yx = dev_y_weighted @ spread.T                                     # P_yx, (pL, nL)
        _, factor_yy = self._factor(dev_y_weighted @ dev_y.T + self._joint_R[:length * p, :length * p])
        measurements = np.concatenate((self._measurements[1:], y[None]))       # (h, p), oldest first
        innovation = measurements[h - length:].reshape(-1) - y_pred
        # One triangular solve gives both the gain root L_yy^-1 P_yx (pL, nL) and the whitened window
        # innovation L_yy^-1 e (pL,).
        solved = solve_lower(factor_yy, np.concatenate((cov_yx, innovation[:, None]), axis=1))
        gain_root, white_innovation = solved[:, :-1], solved[:, -1]
        newest = white_innovation[-p:]
        nis = float(newest @ newest)
        self._gate(nis)
        window_mean = M + gain_root.T @ white_innovation
        window_cov = S - gain_root.T @ gain_root
        window_cov = 0.5 * (window_cov + window_cov.T)

        # Commit (nothing above changed the filter's state).
        filtered_mean = window_mean[-n:].copy()
        filtered_cov = window_cov[-n:, -n:].copy()
        # The innovation of y[k] given y[1..k-1]: the last block of L_yy z (conditioning on the earlier ones).
        self._commit(filtered_mean, filtered_cov, nis, factor_yy[-p:, -p:] @ newest)
        self._history.append((self._mean, self._cov))
        # The window re-runs its inputs every step: keep our own copy of a mutable array or list.
        self._inputs.append(u.copy() if isinstance(u, (np.ndarray, list)) else u)
        self._process_covs.append(process_cov)
        self._measurements = measurements
        self._length = length
        window_means = window_mean.reshape(length, n)
        window_means.flags.writeable = False
        window_cov.flags.writeable = False
        self._window = WindowEstimate(window_means, window_cov)
        return GaussianEstimate(self._mean, self._cov)
