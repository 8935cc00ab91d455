"""Single-chain, iterated receding-horizon UKF: iterated posterior-linearisation smoothing over a sliding window.

Why (measured in the friction experiment): the paper's RUKF (``rukf.py``) starts window k from the filtered
estimate of k - h, so h interleaved recursions run side by side and, in a direction the data do not
determine, the published estimate alternates between them from sample to sample. This filter keeps the
window but runs ONE chain, and uses the window to relinearise instead (the iterated posterior linearisation
smoother of Garcia-Fernandez, Svensson and Sarkka, IEEE TAC 2017, run over a sliding window).

State between steps (window of L <= h samples x[s+1..k], s = k - L):
- the arrival prior N(m_s, P_s) = p(x[s] | y[1..s]);
- per transition j-1 -> j its statistical linear regression (SLR, ``unscented.py``)
  x[j] ~ A_j x[j-1] + b_j + e_j, e_j ~ N(0, Lambda_j + Q_j), with the step's own Q_j and u_j kept;
- per measurement its SLR y[j] ~ H_j x[j] + c_j + v_j, v_j ~ N(0, Omega_j + R) (a linear measurement
  ``measurement_matrix=H`` is exact and needs none).

Step k (y[k], u and Q of the transition into sample k):
1. slide (the window held h samples): one Kalman step of the arrival prior with the oldest transition's
   and measurement's current SLR and y[s+1]; they are dropped, s += 1;
2. new sample: SLR of fx at the current estimate of x[k-1] (the newest smoothed block = the published
   filtered estimate, or the arrival prior on an empty window), SLR of hx at the predicted marginal of
   x[k]; with these, one Kalman step gives the first pass's filtered estimate of x[k] -- exactly the UKF's
   step -- and the innovation (``last_innovation``, ``last_nis``, the ``nis_gate``);
3. M = ``iterations`` passes: condition the window on its measurements with the current SLRs, then, unless
   it is the last pass, recompute every transition's SLR at the smoothed marginal of x[j-1] and every
   measurement's at the smoothed marginal of x[j] (one fx and one hx call for the whole window);
4. output: the newest block is the filtered estimate (published); ``window()`` the smoothed window.

Only the linearisation POINTS use later measurements; the arrival prior is conditioned on y[1..s] only,
so nothing is counted twice. "Condition the window" is the Kalman filter from N(m_s, P_s) through the
window followed by the RTS smoother back to x[s]; it is computed in its batch form, which is the same
Gaussian: the joint prior of x[s..k] under the linearised chain (cross-covariances by S[:, i] = S[:, i-1]
A_i^T), conditioned on the stacked measurements with one Cholesky factor of P_yy. Consequences (proved in
the test suite): for a linear-Gaussian model this filter is the Kalman filter and the RTS smoother for any
h and M (SLR is exact there); with M = 1 nothing is relinearised, so the published estimates are the UKF's
for any model and any h; and the published estimates form one recursion.

Cost per step: one fx call on 2n + 1 sigma points (and one hx call with ``hx``), one Kalman step (two at a
full window), and for each further pass a window conditioning of dimension n(L + 1) plus one fx call on
L(2n + 1) columns (and one hx call). A window's inputs u_j differ from sample to sample: to pass all L
sigma sets through fx in ONE call, give ``input_batch(us, m)``, which returns the single u under which
``fx`` maps column block i (m columns) with us[i] (or None when these inputs cannot be combined). Without
it (or when it returns None), runs of identical inputs share a call.
"""
from typing import NamedTuple

import numpy as np
from scipy.linalg import lapack

from . import validation
from .filter_base import StepUpdate, UnscentedFilterBase, feasible
from .gaussian import WindowEstimate
from .linalg import block_cholesky, block_diagonal, block_view, solve_lower, symmetrise
from .unscented import statistical_linear_regression


class TransitionSLR(NamedTuple):
    """The SLR x[j] ~ A_j x[j-1] + b_j + e_j of one transition j-1 -> j, or a stack (L, ...) of them, oldest first:
    ``slope`` A (n, n), ``image_mean`` z (n,), ``point`` (n,) the mean of x[j-1] it was taken at (b = z - A point),
    ``noise`` Lambda + Q (n, n) the covariance of e, and ``step_cov`` Q (n, n) the step's own process covariance."""

    slope: np.ndarray
    image_mean: np.ndarray
    point: np.ndarray
    noise: np.ndarray
    step_cov: np.ndarray


class MeasurementSLR(NamedTuple):
    """The SLR y[j] ~ H_j x[j] + c_j + v_j of one measurement function ``hx``, or a stack (L, ...) of them:
    ``slope`` H_j (p, n), ``image_mean`` (p,), ``point`` (n,) the mean of x[j] it was taken at, ``residual``
    Omega_j (p, p) (v ~ N(0, Omega_j + R))."""

    slope: np.ndarray
    image_mean: np.ndarray
    point: np.ndarray
    residual: np.ndarray


class SlidingWindow(NamedTuple):
    """The iterated filter's window state: the arrival ``prior`` (mean (n,), cov (n, n)) = p(x[s] | y[1..s]); per
    window sample, oldest first, its ``transitions`` (a stacked TransitionSLR), ``observations`` (a stacked
    MeasurementSLR, empty with a linear measurement), ``inputs`` (the u's, a list) and ``measurements`` (L, p);
    and ``projected``, the bound-projected window of the last step (None: conditioned on demand)."""

    prior: tuple
    transitions: TransitionSLR
    observations: MeasurementSLR
    inputs: list
    measurements: np.ndarray
    projected: WindowEstimate | None = None

    def appended(self, transition: TransitionSLR, observation: MeasurementSLR | None, u, y) -> 'SlidingWindow':
        """The window with a new newest sample (``observation`` None: a linear measurement, none to keep)."""
        return self._replace(transitions=_appended(self.transitions, transition),
                             observations=(self.observations if observation is None
                                           else _appended(self.observations, observation)),
                             inputs=self.inputs + [u], measurements=np.concatenate((self.measurements, y[None])))


def _oldest(stack):
    """The oldest element of a stacked SLR (each field's first row)."""
    return type(stack)._make(field[0] for field in stack)


def _without_oldest(stack):
    return type(stack)._make(field[1:] for field in stack)


def _appended(stack, newest):
    return type(stack)._make(np.concatenate((field, value[None])) for field, value in zip(stack, newest))


class IteratedWindowUKF(UnscentedFilterBase):
    """Single-chain iterated window UKF with horizon ``h`` and ``iterations`` M (passes per step).

    Keywords as ``UnscentedKalmanFilter`` plus ``horizon`` (int >= 1, samples in the window),
    ``iterations`` (int >= 1; M = 1 publishes exactly the UKF's estimates) and ``input_batch`` (see the
    module docstring). ``window()`` gives the smoothed window after each step.

    ``bounds`` (a ``Bounds`` of dimension n, or None): after the last pass the window's stacked mean (nL,) is
    projected onto ``bounds.tiled(L)`` in the metric of the window's joint posterior covariance (nL, nL),
    the receding-horizon way; the published estimate is the projected newest block (its covariance is the
    unprojected posterior's, left as it is) and ``window()`` returns the projected means. The projected
    newest block is where the next transition is linearised; the arrival prior stays the unconstrained
    conditional (nothing else in the window's state changes). With bounds the last pass conditions the
    whole window jointly, for M = 1 too: then the published estimate is the window's (projected) newest
    block, which equals the UKF's step only up to rounding while no bound has been active, and differs from
    it once one was (the UKF step would start from the projected point, the window from the arrival prior).
    """

    def __init__(self, *, fx, hx=None, measurement_matrix=None, Q, R, x0, P0, horizon=4, iterations=2,
                 input_batch=None, alpha=1.0, beta=2.0, kappa=0.0, dQ=None, u_shape=None, nis_gate=None,
                 bounds=None):
        self.horizon = validation.positive_int('horizon', horizon, 1)
        self.iterations = validation.positive_int('iterations', iterations, 1)
        if input_batch is not None and not callable(input_batch):
            raise ValueError(f'input_batch must be callable input_batch(us, m) -> u, got '
                             f'{type(input_batch).__name__}')
        self._input_batch = input_batch
        super().__init__(fx=fx, hx=hx, measurement_matrix=measurement_matrix, Q=Q, R=R, x0=x0, P0=P0,
                         alpha=alpha, beta=beta, kappa=kappa, dQ=dQ, u_shape=u_shape, nis_gate=nis_gate,
                         bounds=bounds)
        n, h = self.n, self.horizon
        picked = self._picked_states
        # Rows of the measured states in a joint vector of L + 1 blocks x[s..k] (block 0, x[s], unmeasured).
        self._allocate_scratch()
        self._joint_measured = (None if picked is None else
                                [(np.arange(1, length + 1)[:, None] * n + picked).reshape(-1)
                                 for length in range(1, h + 1)])
        self._noise_changed()

    def _noise_changed(self) -> None:
        h = self.horizon
        self._joint_R = [np.kron(np.eye(length), self._R) for length in range(1, h + 1)]
        self._joint_H = None if self._H is None else [np.kron(np.eye(length), self._H) for length in range(1, h + 1)]

    # ---- state ---------------------------------------------------------------------------------------
    def _set_state(self, mean, cov) -> None:
        super()._set_state(mean, cov)
        n, p = self.n, self.p
        self._prior = (self._mean, self._cov)          # arrival prior N(m_s, P_s)
        self._length = 0
        # Per window sample, oldest first, (L, ...): transition SLR slope A, image mean z, linearisation point
        # (the mean of x[j-1] it was taken at), transition noise Lambda + Q, the step's Q and u; the
        # measurement; with hx also the measurement SLR (slope, image mean, point = mean of x[j], Omega).
        empty = np.empty
        self._transitions = TransitionSLR(empty((0, n, n)), empty((0, n)), empty((0, n)), empty((0, n, n)),
                                          empty((0, n, n)))
        self._inputs: list = []                         # the window's u's, as fx takes them
        self._measurements = empty((0, p))
        self._observations = MeasurementSLR(empty((0, p, n)), empty((0, p)), empty((0, n)), empty((0, p, p)))
        self._window: WindowEstimate | None = WindowEstimate(np.empty((0, n)), np.empty((0, 0)))

    def window(self) -> WindowEstimate:
        """The window after the last step, oldest first: means (L, n) of x[k-L+1..k] given y[1..k] and their
        joint covariance (nL, nL). L = min(k, h) after k steps (0 before the first). Read-only arrays;
        conditioned on demand from the stored state and cached (steps whose window nobody reads skip it)."""
        if self._window is None:
            means, cov = self._condition(self._prior, self._transitions, self._observations, self._measurements,
                                         'joint')
            n = self.n
            means = means[1:]
            cov = cov[n:, n:]
            means.flags.writeable = False
            cov.flags.writeable = False
            self._window = WindowEstimate(means, cov)
        return self._window

    # ---- step ----------------------------------------------------------------------------------------
    def _step_impl(self, y, u, process_cov) -> StepUpdate:
        """The iterated window UKF's step (the module docstring's 1-4). ``last_innovation`` is the innovation of
        y against its prediction from the previous estimate (the first pass, as in the UKF), ``last_nis`` its
        normalised square."""
        window = self._slid_window()
        transition, observation, first_pass = self._new_sample(y, u, process_cov)
        window = window.appended(transition, observation, u, y)
        mean, cov = first_pass[:2]
        # 3. Further passes: condition the window, relinearise at the smoothed marginals, condition again.
        prior, measurements = window.prior, window.measurements
        transitions, observations = window.transitions, window.observations
        bounds = self.bounds
        if self.iterations > 1:
            for _ in range(self.iterations - 1):
                means, covs = self._condition(prior, transitions, observations, measurements, 'marginals')
                transitions, observations = self._relinearise(means, covs, transitions, observations, window.inputs)
            if bounds is None:
                mean, cov = self._condition(prior, transitions, observations, measurements, 'newest')
        projected = None
        if bounds is not None:
            mean, cov, projected = self._bounded_window(prior, transitions, observations, measurements)
        # 4. The frame commits (nothing above changed the filter's state).
        window = window._replace(transitions=transitions, observations=observations, projected=projected)
        return StepUpdate(mean, cov, first_pass[2], first_pass[3], window)

    def _commit_window(self, window: 'SlidingWindow') -> None:
        self._prior = window.prior
        self._transitions, self._observations = window.transitions, window.observations
        self._inputs, self._measurements = window.inputs, window.measurements
        self._length = window.measurements.shape[0]
        self._window = window.projected         # None: conditioned on demand by window()

    def _slid_window(self) -> 'SlidingWindow':
        """1. Slide: when the window holds h samples, the oldest leaves; the arrival prior takes its Kalman step."""
        window = SlidingWindow(self._prior, self._transitions, self._observations, self._inputs, self._measurements)
        if self._length < self.horizon:
            return window
        oldest_observation = None if self._H is not None else _oldest(window.observations)
        prior = self._kalman_step(window.prior, _oldest(window.transitions), oldest_observation,
                                  window.measurements[0])
        return SlidingWindow(prior, _without_oldest(window.transitions), _without_oldest(window.observations),
                             window.inputs[1:], window.measurements[1:])

    def _new_sample(self, y, u, process_cov):
        """2. The new sample: SLR of fx at the current estimate of x[k-1] (the UKF's prediction), SLR of hx at the
        predicted marginal of x[k] (None with a linear measurement), and the first pass's Kalman step (the UKF's
        update): ``(transition, observation, (mean, cov, nis, innovation))``."""
        points = self._points
        wc = points.wc
        _, factor = self._factor(self._cov)
        images = self._propagate(self._mean[:, None] + points.spread(factor), u)
        slope, image_mean, residual = statistical_linear_regression(images[None], factor, points)
        dev = images - image_mean[0][:, None]
        mean_pred = image_mean[0]
        cov_pred = (dev * wc) @ dev.T + process_cov
        transition = TransitionSLR(slope[0], mean_pred, self._mean, residual[0] + process_cov, process_cov)
        observation = None
        if self._H is None:
            cov_pred, factor_pred = self._factor(cov_pred)
            spread = points.spread(factor_pred)
            obs = self._observe(mean_pred[:, None] + spread)
            h_slope, y_mean, h_residual = statistical_linear_regression(obs[None], factor_pred, points)
            observation = MeasurementSLR(h_slope[0], y_mean[0], mean_pred, h_residual[0])
            y_pred = y_mean[0]
            dev_y_weighted = (obs - y_pred[:, None]) * wc
            cov_yx = dev_y_weighted @ spread.T                                  # P_yx, (p, n)
            cov_yy = dev_y_weighted @ (obs - y_pred[:, None]).T + self._R
        else:
            y_pred, cov_yx, cov_yy = self._linear_measurement(mean_pred, cov_pred)
        return transition, observation, self._gain_update(mean_pred, cov_pred, y, y_pred, cov_yx, cov_yy)

    # ---- pieces --------------------------------------------------------------------------------------
    def _bounded_window(self, prior, transitions, observations, measurements):
        """The window's means conditioned jointly and, when they violate the bounds, projected onto
        ``bounds.tiled(L)`` in the window's joint covariance's metric. Returns (the newest block's mean (n,),
        its covariance (n, n), the projected window as a read-only WindowEstimate or None when no bound was
        active -- window() then conditions it on demand, as without bounds)."""
        n = self.n
        means, newest_cov, joint = self._condition(prior, transitions, observations, measurements, 'window')
        window_mean = means[n:]                                                  # blocks 1..L, (nL,)
        length = window_mean.size // n
        window_bounds = self._window_bounds(length)
        if feasible(window_mean, window_bounds):
            return window_mean[-n:].copy(), newest_cov, None
        prior_cov, gain_root = joint
        cov = symmetrise(prior_cov[n:, n:] - gain_root[:, n:].T @ gain_root[:, n:])
        projected = self._project(window_mean, cov, window_bounds).reshape(length, n)
        projected.flags.writeable = False
        cov.flags.writeable = False
        return projected[-1].copy(), newest_cov, WindowEstimate(projected, cov)

    def _kalman_step(self, prior, transition, observation, y):
        """One Kalman step of ``prior`` (mean (n,), cov (n, n)) through one linearised transition and
        measurement; returns the filtered (mean, cov)."""
        mean, cov = prior
        slope = transition.slope
        mean_pred = transition.image_mean + slope @ (mean - transition.point)
        cov_pred = slope @ cov @ slope.T + transition.noise
        if self._H is None:
            h_slope = observation.slope
            y_pred = observation.image_mean + h_slope @ (mean_pred - observation.point)
            cov_yx = h_slope @ cov_pred
            cov_yy = cov_yx @ h_slope.T + observation.residual + self._R
        else:
            y_pred, cov_yx, cov_yy = self._linear_measurement(mean_pred, cov_pred)
        _, factor_yy = self._factor(cov_yy)
        solved = solve_lower(factor_yy, np.concatenate((cov_yx, (y - y_pred)[:, None]), axis=1))
        gain_root, white = solved[:, :-1], solved[:, -1]
        return mean_pred + gain_root.T @ white, symmetrise(cov_pred - gain_root.T @ gain_root)

    def _condition(self, prior, transitions, observations, measurements, what):
        """Gaussian of x[s..k] (L + 1 blocks) given the arrival prior, the window's linearised transitions
        and its measurements: the batch form of Kalman filter + RTS smoother.

        ``what``: 'marginals' -> means (L+1, n), covariances (L+1, n, n); 'newest' -> mean (n,), cov (n, n)
        of x[k]; 'joint' -> means (L+1, n), joint covariance (n(L+1), n(L+1)); 'window' -> stacked means
        (n(L+1),), the cov (n, n) of x[k], and (prior covariance, L_yy^-1 P_yx) to form the joint one.
        """
        n, p = self.n, self.p
        length = transitions.slope.shape[0]
        prior_mean, prior_cov = self._joint_prior(prior, transitions)
        y_pred, cov_yx, cov_yy = self._stacked_measurement(prior_mean, prior_cov, observations, length)
        _, factor_yy = self._factor(cov_yy)
        innovation = measurements.reshape(-1) - y_pred
        if what == 'newest':
            solved = solve_lower(factor_yy, np.concatenate((cov_yx[:, -n:], innovation[:, None]), axis=1))
            gain_root, white = solved[:, :-1], solved[:, -1]
            return prior_mean[-n:] + white @ gain_root, prior_cov[-n:, -n:] - gain_root.T @ gain_root
        solved = solve_lower(factor_yy, np.concatenate((cov_yx, innovation[:, None]), axis=1))
        gain_root, white = solved[:, :-1], solved[:, -1]
        if what == 'window':
            newest = gain_root[:, -n:]
            return (prior_mean + white @ gain_root, prior_cov[-n:, -n:] - newest.T @ newest,
                    (prior_cov, gain_root))
        means = (prior_mean + white @ gain_root).reshape(length + 1, n)
        if what == 'joint':
            return means, symmetrise(prior_cov - gain_root.T @ gain_root)
        blocks = gain_root.reshape(length * p, length + 1, n).transpose(1, 0, 2)   # (L+1, pL, n)
        # (Not symmetrised: they are only factored, and LAPACK reads one triangle.)
        return means, block_view(prior_cov, length + 1, n) - blocks.transpose(0, 2, 1) @ blocks

    def _joint_prior(self, prior, transitions):
        """Joint prior of x[s..k] under the linearised chain x[j] = A_j x[j-1] + b_j + e_j (b_j = z_j - A_j point_j):
        mean (n(L+1),), covariance (n(L+1), n(L+1)). With U = I - (A_j on the block subdiagonal),
        U X = [m_s; b] + [x[s] - m_s; e], so the mean is U^-1 [m_s; b] and the covariance U^-1 D U^-T,
        D = blockdiag(P_s, Lambda_j + Q_j). Two unit-triangular solves for any L (no Python loop over the window)."""
        n = self.n
        slopes = transitions.slope
        length = slopes.shape[0]
        d = n * (length + 1)
        chain, subdiagonal, rhs, diagonal = self._chain_buffers(length)
        subdiagonal[...] = -slopes
        diagonal[0] = prior[1]
        diagonal[1:] = transitions.noise
        rhs[:n, d] = prior[0]
        rhs[n:, d] = (transitions.image_mean[:, :, None] - slopes @ transitions.point[:, :, None]).reshape(-1)
        solved, _ = lapack.dtrtrs(chain, rhs, lower=1, unitdiag=1)
        # U^-1 (U^-1 D)^T = S; LAPACK returns it in Fortran order, so its transpose (also S) is C-ordered.
        return solved[:, d], lapack.dtrtrs(chain, solved[:, :d].T, lower=1, unitdiag=1)[0].T

    def _stacked_measurement(self, prior_mean, prior_cov, observations, length):
        """Predicted moments of the stacked measurements of blocks 1..L under the joint prior: ``(y_pred (pL,),
        P_yx (pL, n(L+1)), P_yy (pL, pL))``, with each measurement's SLR (hx) or the linear H."""
        n, p = self.n, self.p
        R_joint = self._joint_R[length - 1]
        if self._H is None:
            d = prior_cov.shape[0]
            h_slopes = observations.slope
            rows = prior_cov[n:].reshape(length, n, d)
            cov_yx = (h_slopes @ rows).reshape(length * p, d)                  # blockdiag(H_j) S, (pL, d)
            deviations = prior_mean[n:].reshape(length, n) - observations.point
            y_pred = (observations.image_mean + (h_slopes @ deviations[:, :, None])[:, :, 0]).reshape(-1)
            cov_yy = np.einsum('ajn,jqn->ajq', cov_yx[:, n:].reshape(length * p, length, n),
                               h_slopes).reshape(length * p, length * p) + R_joint
            block_view(cov_yy, length, p)[...] += observations.residual
        elif self._joint_measured is None:
            H_joint = self._joint_H[length - 1]
            cov_yx = H_joint @ prior_cov[n:]
            y_pred = H_joint @ prior_mean[n:]
            cov_yy = cov_yx[:, n:] @ H_joint.T + R_joint
        else:
            picked = self._joint_measured[length - 1]
            cov_yx = prior_cov[picked]
            y_pred = prior_mean[picked]
            cov_yy = cov_yx[:, picked] + R_joint
        return y_pred, cov_yx, cov_yy

    _SCRATCH = ('_buffers',)

    def _allocate_scratch(self) -> None:
        self._buffers: dict[int, tuple[np.ndarray, ...]] = {}  # window length -> its work arrays, made on first use

    def _chain_buffers(self, length):
        """Reused work arrays of the joint prior for a window of ``length``: U = I with a block subdiagonal
        (d, d) and a view of that subdiagonal (L, n, n); the right-hand side (d, d + 1) and a view of its
        diagonal blocks (L + 1, n, n). Only the views (and the last column) are ever written, so the rest
        keeps its identity / zeros; LAPACK copies its inputs, so reuse is safe."""
        buffers = self._buffers.get(length)
        if buffers is None:
            n = self.n
            d = n * (length + 1)
            chain, rhs = np.eye(d), np.zeros((d, d + 1))
            buffers = (chain, block_view(chain, length, n, n), rhs, block_view(rhs, length + 1, n))
            self._buffers[length] = buffers
        return buffers

    def _relinearise(self, means, covs, transitions, observations, inputs):
        """Every transition's SLR at the smoothed marginal of x[j-1] and (with hx) every measurement's at
        that of x[j]; ``means`` (L+1, n), ``covs`` (L+1, n, n) of x[s..k]. One fx (and one hx) call."""
        n = self.n
        points = self._points
        m = points.num_points
        length = means.shape[0] - 1
        _, factors, block_factor = block_cholesky(block_diagonal(covs), length + 1, n, self._factor)
        sigma = means[:, :, None] + points.spread(factors)                      # (L+1, n, m)
        images = self._propagate_stack(sigma[:-1], inputs)                     # (L, n, m)
        slope, image_mean, residual = statistical_linear_regression(images, block_factor[:-n, :-n], points)
        step_covs = transitions.step_cov
        transitions = TransitionSLR(slope, image_mean, means[:-1], residual + step_covs, step_covs)
        if self._H is None:
            stacked = sigma[1:].transpose(1, 0, 2).reshape(n, length * m)
            obs = self._observe(stacked).reshape(self.p, length, m).transpose(1, 0, 2)
            h_slope, y_mean, h_residual = statistical_linear_regression(obs, block_factor[n:, n:], points)
            observations = MeasurementSLR(h_slope, y_mean, means[1:], h_residual)
        return transitions, observations

    def _propagate_stack(self, sigma, inputs):
        """fx of K sigma sets (K, n, m), set i under inputs[i]: (K, n, m), in as few fx calls as possible."""
        count, n, m = sigma.shape
        batched = None if self._input_batch is None or count == 1 else self._input_batch(inputs, m)
        if batched is not None:
            columns = sigma.transpose(1, 0, 2).reshape(n, count * m)
            return self._propagate(columns, batched).reshape(n, count, m).transpose(1, 0, 2)
        groups = _runs(inputs)
        out = np.empty_like(sigma)
        for start, stop, u in groups:
            columns = sigma[start:stop].transpose(1, 0, 2).reshape(n, (stop - start) * m)
            out[start:stop] = self._propagate(columns, u).reshape(n, stop - start, m).transpose(1, 0, 2)
        return out


def _runs(inputs):
    """[(start, stop, u)]: maximal runs of identical (the same object, or equal floats) inputs."""
    runs = []
    for i, u in enumerate(inputs):
        if runs and _same_input(runs[-1][2], u):
            runs[-1] = (runs[-1][0], i + 1, runs[-1][2])
        else:
            runs.append((i, i + 1, u))
    return runs


def _same_input(a, b) -> bool:
    if a is b:
        return True
    if type(a) is float and type(b) is float:
        return a == b
    return False
