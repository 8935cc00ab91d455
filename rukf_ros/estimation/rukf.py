"""The receding-horizon unscented Kalman filter (RUKF) of Srang & Yamakita, as built here (docs/algorithms.md).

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

Pipelining (how the time update is scheduled, not what it computes): the chain of window k starts from
the filtered estimate at s = k - h and its i-th transition uses only (u, Q) of sample s + 1 + i, never a
measurement. So the chain of window k can be advanced one transition per sample from sample s + 1 on: at
every sample the open chains (windows k .. k + h - 1, at most h) all take the transition into this
sample, with the same (u, Q), in ONE vectorised fx call over all their sigma points; the oldest chain is
then complete and is this sample's window prior. Each chain transition is computed exactly once, as
before; only the order changes (so per-step inputs need not be stored and re-run).
"""
from typing import NamedTuple

import numpy as np
from scipy.linalg import lapack

from . import validation
from .filter_base import StepUpdate, UnscentedFilterBase, feasible
from .gaussian import WindowEstimate
from .linalg import BlockFactor, block_cholesky, block_view, solve_lower, symmetrise
from .sigma_points import MerweScaledSigmaPoints


class RecedingHorizonUKF(UnscentedFilterBase):
    """RUKF with horizon ``h`` (window length) for ``x[k] = fx(x[k-1], u) + v``, ``y[k] = hx(x[k]) + w``.

    Keywords as ``UnscentedKalmanFilter`` plus ``horizon`` (int >= 1); ``measurement_matrix`` H (p, n)
    instead of ``hx`` declares a linear measurement (closed-form update with H^a = blockdiag(H), identical
    to the unscented update up to rounding). ``window()`` gives the smoothed window after each step. Cost
    per step: one ``fx`` call on the sigma points of the (at most h) open chains, h(2n+1) columns; one
    joint measurement update of dimension nh (with ``hx``: 2nh + 1 sigma points, an nh x nh Cholesky
    factor and one ``hx`` call; with ``measurement_matrix``: two small matrix products).

    ``bounds`` (a ``Bounds`` of dimension n, or None): after the window update the window's stacked mean
    (nL,) is projected onto ``bounds.tiled(L)`` in the metric of the window's joint posterior covariance
    (nL, nL), the receding-horizon way; the published (filtered) estimate is the projected newest block and
    ``window()`` returns the projected means. Covariances are left as they are. The projected newest block
    is the filter's state (later chains start from it). With bounds each step conditions the whole window's
    mean (the window covariance only when a bound is active).
    """

    def __init__(self, *, fx, hx=None, measurement_matrix=None, Q, R, x0, P0, horizon=4, alpha=1.0, beta=2.0,
                 kappa=0.0, dQ=None, u_shape=None, nis_gate=None, bounds=None):
        self.horizon = validation.positive_int('horizon', horizon, 1)
        super().__init__(fx=fx, hx=hx, measurement_matrix=measurement_matrix, Q=Q, R=R, x0=x0, P0=P0,
                         alpha=alpha, beta=beta, kappa=kappa, dQ=dQ, u_shape=u_shape, nis_gate=nis_gate,
                         bounds=bounds)
        n, p, h = self.n, self.p, self.horizon
        # Joint sigma sets, one per window length (weights depend on the dimension nL).
        self._joint_points = [MerweScaledSigmaPoints(n * length, self.alpha, self.beta, self.kappa)
                              for length in range(1, h + 1)]
        # R^a = blockdiag(R) for each window length L, (pL, pL).
        self._joint_R = [np.kron(np.eye(length), self._R) for length in range(1, h + 1)]
        self._allocate_scratch()
        # 1 / (2s) of the regression (see _regressed_rows).
        self._regression_scale = 0.5 / self._points.scale
        # H^a = blockdiag(H) for each window length L, (pL, nL), for a linear measurement.
        self._joint_H = (None if self._H is None
                         else [np.kron(np.eye(length), self._H) for length in range(1, h + 1)])
        # When H picks states: their indices in a window of L blocks, block-major like H^a (a strided slice
        # when p = 1, so the selections are views).
        picked = self._picked_states
        self._joint_measured = (
            None if picked is None
            else [slice(int(picked[0]), None, n)] * h if p == 1
            else [(np.arange(length)[:, None] * n + picked).reshape(-1) for length in range(1, h + 1)])

    _SCRATCH = ('_head_blocks',)

    def _allocate_scratch(self) -> None:
        # Block-diagonal matrices of the chain heads, one per chain count C: (Cn, Cn) and a view (C, n, n) of
        # its diagonal blocks.
        n = self.n
        self._head_blocks = []
        for chains in range(1, self.horizon + 1):
            blocks = np.zeros((chains * n, chains * n))
            self._head_blocks.append((blocks, block_view(blocks, chains, n)))

    def _noise_changed(self) -> None:
        self._joint_R = [np.kron(np.eye(length), self._R) for length in range(1, self.horizon + 1)]

    def _set_state(self, mean, cov) -> None:
        super()._set_state(mean, cov)
        n, h = self.n, self.horizon
        # Open chains, oldest first; chain c becomes the window prior c + 1 samples from now. All are held in
        # one stack, right-aligned: chain c's predicted window so far (oldest block first) fills the last
        # L_c blocks of means (C, nh) and covs (C, nh, nh); the rest is zero. The right alignment puts
        # every chain's newest block at the same place, so one batched operation extends all of them.
        self._chain_means = np.zeros((0, n * h))
        self._chain_covs = np.zeros((0, n * h, n * h))
        self._measurements = np.zeros((h, self.p))
        self._length = 0
        self._window: WindowEstimate | None = WindowEstimate(np.empty((0, n)), np.empty((0, 0)))

    def window(self) -> WindowEstimate:
        """The window after the last step, oldest first: means (L, n) and joint covariance (nL, nL).

        L = min(k, h) after k steps (L = 0 before the first step). Read-only arrays. Conditioned on demand
        from the step's stored update and cached, so steps whose window nobody reads do not pay for it.
        """
        if self._window is None:
            M, S, cov_yx, factor_yy, white_innovation = self._window_update
            gain_root = solve_lower(factor_yy, cov_yx)                         # L_yy^-1 P_yx, (pL, nL)
            window_mean = M + white_innovation @ gain_root
            window_cov = symmetrise(S - gain_root.T @ gain_root)
            window_means = window_mean.reshape(-1, self.n)
            window_means.flags.writeable = False
            window_cov.flags.writeable = False
            self._window = WindowEstimate(window_means, window_cov)
        return self._window

    def _factor_heads(self, old_heads, newest) -> BlockFactor:
        """Cholesky factors of the chains' newest blocks: the open chains' ``old_heads`` (C-1, n, n) and the
        new chain's ``newest`` (n, n), in one LAPACK call on their block-diagonal matrix (``block_cholesky``: any
        that lost positive definiteness is repaired and counted), which also gives the regression its triangular
        block matrix for free."""
        chains = old_heads.shape[0] + 1
        blocks, diagonal = self._head_blocks[chains - 1]   # off-diagonal blocks are zero and never written
        diagonal[:-1] = old_heads
        diagonal[-1] = newest
        return block_cholesky(blocks, chains, self.n, self._factor)

    def _step_impl(self, y, u, process_cov) -> StepUpdate:
        """The RUKF's step: every open chain (and a new one) takes the transition into this sample; the oldest
        is the window prior, updated jointly by the window's measurements (paper eq. 27).

        ``last_innovation`` is the innovation of y given all earlier measurements, ``last_nis`` its normalised
        square."""
        chain_means, chain_covs = self._advance_chains(u, process_cov)
        # The oldest chain is this sample's window prior: L = min(k, h) blocks.
        n, p, h = self.n, self.p, self.horizon
        length = min(self._length + 1, h)
        M = chain_means[0, -n * length:]
        S = chain_covs[0, -n * length:, -n * length:]
        S, y_pred, cov_yx, cov_yy = self._window_measurement(M, S, length)
        _, factor_yy = self._factor(cov_yy)
        measurements = np.concatenate((self._measurements[1:], y[None]))       # (h, p), oldest first
        innovation = measurements[h - length:].reshape(-1) - y_pred
        # The filtered estimate is the newest block, so only the newest n columns of the gain root are
        # needed here; the whole window is conditioned when window() asks for it. One triangular solve
        # gives both L_yy^-1 P_yx[:, newest] (pL, n) and the whitened window innovation L_yy^-1 e (pL,).
        bounds = self.bounds
        if bounds is None:
            solved = solve_lower(factor_yy, np.concatenate((cov_yx[:, -n:], innovation[:, None]), axis=1))
        else:  # the whole window's mean is needed to test it against the bounds
            solved = solve_lower(factor_yy, np.concatenate((cov_yx, innovation[:, None]), axis=1))
        gain_root, white_innovation = solved[:, :-1], solved[:, -1]
        newest = white_innovation[-p:]
        nis = float(newest @ newest)
        self._gate(nis)
        window = None
        if bounds is None:
            filtered_mean = M[-n:] + white_innovation @ gain_root
        else:
            filtered_mean, window = self._bounded_window(M + white_innovation @ gain_root, S, gain_root, length)
            gain_root = gain_root[:, -n:]
        filtered_cov = S[-n:, -n:] - gain_root.T @ gain_root
        first = 1 if length == h else 0                       # the complete chain is retired
        # The innovation of y[k] given y[1..k-1]: the last block of L_yy z (conditioning on the earlier ones).
        return StepUpdate(filtered_mean, filtered_cov, nis, factor_yy[-p:, -p:] @ newest,
                          _ChainState(chain_means[first:], chain_covs[first:], measurements, length, window,
                                      (M, S, cov_yx, factor_yy, white_innovation)))

    def _commit_window(self, state: '_ChainState') -> None:
        self._chain_means, self._chain_covs = state.chain_means, state.chain_covs
        self._measurements = state.measurements
        self._length = state.length
        self._window = state.window             # None: conditioned on demand by window()
        self._window_update = state.window_update

    def _advance_chains(self, u, process_cov):
        """Time update: a new chain starts from the current filtered estimate (it will be the window prior
        h - 1 samples from now); every open chain takes the transition into this sample, all in one ``fx`` call.
        Returns the chains one block longer, right-aligned: means (C, nh), covariances (C, nh, nh)."""
        n, h = self.n, self.horizon
        points = self._points
        wm, wc, m = points.wm, points.wc, points.num_points
        old_means, old_covs = self._chain_means, self._chain_covs                # (C-1, nh), (C-1, nh, nh)
        chains = old_means.shape[0] + 1
        if chains > 1:
            heads_mean = np.concatenate((old_means[:, -n:], self._mean[None]))  # newest blocks, (C, n)
        else:
            heads_mean = self._mean[None]
        heads_used, factors, block_factor = self._factor_heads(old_covs[:, -n:, -n:], self._cov)
        spreads = points.spread(factors)                                       # (C, n, m)
        # One fx call for all chains: (C, n, m) -> (n, C m) -> fx -> (C, n, m).
        sigma = (heads_mean[:, :, None] + spreads).transpose(1, 0, 2).reshape(n, chains * m)
        images_by_state = self._propagate(sigma, u).reshape(n, chains, m)
        images = images_by_state.transpose(1, 0, 2)
        means_next = images @ wm                                               # (C, n)
        dev = images - means_next[:, :, None]
        dev_weighted = dev * wc
        # Each chain one block longer: shift its window one block left, append the new block.
        chain_means = np.zeros((chains, n * h))
        chain_covs = np.zeros((chains, n * h, n * h))
        if chains > 1:
            chain_means[:-1, :-n] = old_means[:, n:]
            chain_covs[:-1, :-n, :-n] = old_covs[:, n:, n:]
            if heads_used is not None:  # repaired: the window keeps the matrix actually used
                chain_covs[:-1, -2 * n:-n, -2 * n:-n] = heads_used[:-1]
            new_rows = self._regressed_rows(images_by_state, block_factor, chain_covs)   # S[i, j], j < i
            chain_covs[:-1, -n:, :-n] = new_rows
            chain_covs[:-1, :-n, -n:] = new_rows.transpose(0, 2, 1)  # (from the fresh array: 2x cheaper)
        # LAPACK reads one triangle, so the chain's blocks are symmetrised only at the end.
        chain_covs[:, -n:, -n:] = dev_weighted @ dev.transpose(0, 2, 1) + process_cov
        chain_means[:, -n:] = means_next
        return chain_means, chain_covs

    def _regressed_rows(self, images_by_state, block_factor, chain_covs):
        """The open chains' new block's cross-covariances S[i, j] = A S[i-1, j] with every earlier block j, (C-1, n,
        n(h-1)), by regression on the previous block: C = cov(x[i-1], x[i]), A = C^T S[i-1,i-1]^-1. With the sigma
        points [0, sL, -sL] (S = L L^T, weights 1 / (2 s^2)) C = L D^T / (2s), D the differences of the images of
        the +/- points, so A^T = L^-T D^T / (2s): one triangular solve for all chains on the block-diagonal factor
        (no LU of S, no cross-covariance product). (Taken in fx's layout, D (n, C-1, n) read as (n, (C-1) n) and
        transposed IS the stacked D^T in Fortran order, and the solution read back the same way is A: no copies
        either side.)"""
        n = self.n
        chains = images_by_state.shape[1]
        old = (chains - 1) * n
        differences = images_by_state[:, :-1, 1:n + 1] - images_by_state[:, :-1, n + 1:]  # D, (n, C-1, n)
        gain_t, _ = lapack.dtrtrs(block_factor[:old, :old], differences.reshape(n, old).T, lower=1, trans=1)
        gain = gain_t.T.reshape(n, chains - 1, n).transpose(1, 0, 2)          # 2s A, (C-1, n, n)
        return (gain @ chain_covs[:-1, -2 * n:-n, :-n]) * self._regression_scale

    def _window_measurement(self, M, S, length):
        """The predicted moments of the window's stacked measurements given its prior N(M (nL,), S (nL, nL)):
        ``(S as used, y_pred (pL,), P_yx (pL, nL), P_yy (pL, pL))``. With ``hx``: 2nL + 1 joint sigma points and
        one ``hx`` call for all blocks; with a linear H^a = blockdiag(H): the closed form they give exactly."""
        n, p = self.n, self.p
        R_joint = self._joint_R[length - 1]
        if self._H is None:
            joint = self._joint_points[length - 1]
            m = joint.num_points
            S, factor = self._factor(S)
            spread = joint.spread(factor)                                      # (nL, m)
            chi = M[:, None] + spread
            # One hx call for all blocks: (nL, m) -> (n, L m) -> hx -> (p, L m) -> (pL, m).
            stacked = chi.reshape(length, n, m).transpose(1, 0, 2).reshape(n, length * m)
            obs = self._observe(stacked).reshape(p, length, m).transpose(1, 0, 2).reshape(length * p, m)
            y_pred = obs @ joint.wm
            dev_y = obs - y_pred[:, None]
            dev_y_weighted = dev_y * joint.wc
            cov_yx = dev_y_weighted @ spread.T                                 # P_yx, (pL, nL)
            cov_yy = dev_y_weighted @ dev_y.T + R_joint
        elif self._joint_measured is None:
            H_joint = self._joint_H[length - 1]                                # (pL, nL)
            y_pred = H_joint @ M
            cov_yx = H_joint @ S                                               # P_yx = H^a S, (pL, nL)
            cov_yy = cov_yx @ H_joint.T + R_joint                              # H^a S H^a^T + R^a
        else:
            # H picks states: the same products, as indexing.
            picked = self._joint_measured[length - 1]
            y_pred = M[picked]
            cov_yx = S[picked]
            cov_yy = cov_yx[:, picked] + R_joint
        return S, y_pred, cov_yx, cov_yy

    def _bounded_window(self, window_mean, S, gain_root, length):
        """The window's updated mean (nL,), projected onto ``bounds.tiled(L)`` in the metric of its joint posterior
        covariance when it violates them: ``(the newest block (n,), the projected window or None)``."""
        window_bounds = self._window_bounds(length)
        window = None
        if not feasible(window_mean, window_bounds):
            window_cov = symmetrise(S - gain_root.T @ gain_root)
            window_mean = self._project(window_mean, window_cov, window_bounds)
            window_means = window_mean.reshape(length, self.n)
            window_means.flags.writeable = False
            window_cov.flags.writeable = False
            window = WindowEstimate(window_means, window_cov)
        return window_mean[-self.n:].copy(), window


class _ChainState(NamedTuple):
    """The RUKF's state after a step: the open chains (right-aligned means (C, nh), covariances (C, nh, nh)), the
    last h measurements (h, p), the window length L, the projected window (or None) and the window update
    ``(M, S, P_yx, factor of P_yy, L_yy^-1 e)`` that ``window()`` conditions on demand."""

    chain_means: np.ndarray
    chain_covs: np.ndarray
    measurements: np.ndarray
    length: int
    window: WindowEstimate | None
    window_update: tuple
