"""Compiled steps of the three filters on the motor model, measured by its first state (the encoder angle).

Each kernel is one ``step()`` of its reference class (``rukf_ros.estimation``: ``ukf.py``, ``rukf.py``,
``iterated_rukf.py``) with ``fx`` the motor process model and ``measurement_matrix`` the first row of the
identity (p = 1), written as loops: it takes the filter's state arrays and returns the new ones plus a status,
and never changes its inputs, so a failed step (a status other than ``OK``) leaves the filter as it was. What
stays in Python (``filters.py``): input checks, the bound projection when a bound is active, commit.

Shapes: n states, h horizon, L = window length; ``model`` from ``motor_field.model_constants``.
"""
import math

import numpy as np
from numba import njit

from .algebra import (
    GATED,
    OK,
    factor_or_repair,
    matmul,
    matmul_transposed,
    matvec,
    minus_gram,
    publishable,
    regression,
    regression_slope,
    sigma_points,
    solve_lower_into,
    weighted_moments,
)
from .motor_field import LOG_OMEGA_S_LIMIT, propagate, propagate_into


@njit(cache=True)
def scalar_update(mean_pred, cov_pred, y, R, reference_variance, counter):
    """Kalman update of N(mean_pred, cov_pred) by y = x[0] + w, w ~ N(0, R): (mean, cov, nis, innovation,
    status); the covariance is not symmetrised (the callers do, as the reference)."""
    n = mean_pred.shape[0]
    cov_yy = np.empty((1, 1))
    cov_yy[0, 0] = cov_pred[0, 0] + R
    factor = np.empty((1, 1))
    status = factor_or_repair(cov_yy, reference_variance, factor, counter)
    innovation = y - mean_pred[0]
    root = factor[0, 0]
    white = innovation / root
    gain_root = np.empty(n)
    for i in range(n):
        gain_root[i] = cov_pred[0, i] / root
    mean = np.empty(n)
    cov = np.empty((n, n))
    for i in range(n):
        mean[i] = mean_pred[i] + gain_root[i] * white
        for j in range(n):
            cov[i, j] = cov_pred[i, j] - gain_root[i] * gain_root[j]
    return mean, cov, white * white, innovation, status


@njit(cache=True)
def symmetrised(cov):
    """``(cov + cov.T) / 2``."""
    return 0.5 * (cov + cov.T)


# The filters' constants travel in two arrays (numba's call overhead grows with every argument):
# ``constants`` (13,) and ``vectors`` (4, 2n + 1) rows wm, wc, lower bounds, upper bounds (the last two n long).
R_, SCALE, REFERENCE_VARIANCE, NIS_GATE, J_, MAX_SUBSTEP, NEG_INV_WS2, OMEGA_ROW, LOG_OMEGA_S, HORIZON, ITERATIONS, \
    BATCH_DT, BOUNDED = range(13)
CONSTANTS = 13


@njit(cache=True)
def unpack(constants, vectors, n):
    """(R, model, wm, wc, scale, reference variance, nis gate, lower (n,), upper (n,)) from the packed arrays."""
    model = (constants[J_], constants[MAX_SUBSTEP], constants[NEG_INV_WS2], int(constants[OMEGA_ROW]),
             constants[LOG_OMEGA_S] != 0.0)
    return (constants[R_], model, vectors[0], vectors[1], constants[SCALE], constants[REFERENCE_VARIANCE],
            constants[NIS_GATE], vectors[2, :n], vectors[3, :n])


@njit(cache=True)
def ukf_step(mean, cov, process_cov, torque, dt, y, constants, vectors):
    """One UKF step: (mean (n,), cov (n, n), nis, innovation, status, repairs). With bounds the sigma points are
    clipped onto them before F (the UKF's rule)."""
    n = mean.shape[0]
    R, model, wm, wc, scale, reference_variance, nis_gate, lower, upper = unpack(constants, vectors, n)
    clip = constants[BOUNDED] != 0.0
    counter = np.zeros(1, dtype=np.int64)
    work = cov.copy()
    factor = np.empty((n, n))
    status = factor_or_repair(work, reference_variance, factor, counter)
    if status != OK:
        return mean.copy(), cov.copy(), math.nan, math.nan, status, counter[0]
    sigma = sigma_points(mean, factor, scale)
    if clip:
        for r in range(n):
            for c in range(sigma.shape[1]):
                sigma[r, c] = min(max(sigma[r, c], lower[r]), upper[r])
    images, status = propagate(sigma, torque, dt, model)
    if status != OK:
        return mean.copy(), cov.copy(), math.nan, math.nan, status, counter[0]
    mean_pred, cov_pred = weighted_moments(images, wm, wc, process_cov)
    new_mean, new_cov, nis, innovation, status = scalar_update(mean_pred, cov_pred, y, R, reference_variance, counter)
    if status == OK and not nis <= nis_gate:
        status = GATED
    new_cov = symmetrised(new_cov)
    if status == OK:
        status = publishable(new_mean, new_cov, reference_variance, counter)
    return new_mean, new_cov, nis, innovation, status, counter[0]


@njit(cache=True)
def rukf_step(mean, cov, chain_means, chain_covs, length, measurements, update_out, process_cov, torque, dt, y,
              constants, vectors):
    """One step of the paper's RUKF (``RecedingHorizonUKF.step``, pipelined chains) with a linear measurement of
    the first state. ``chain_means`` (C-1, nh), ``chain_covs`` (C-1, nh, nh) the open chains, right-aligned;
    ``measurements`` (h, 1); ``length`` the previous window length.

    Returns (filtered mean (n,), filtered cov (n, n), nis, innovation (scaled back, the reference's
    last_innovation), new chain means (C, nh), new chain covs (C, nh, nh), window length L, measurements (h, 1),
    status, repairs). The window's update goes into ``update_out`` (flat, at least nh (2 + nh + h) + h (h + 1)), one
    after the other for d = nL: the prior mean M (d,), its covariance S (d, d), P_yx (L, d), the factor of P_yy
    (L, L), the whitened window innovation (L,) and, with bounds, the window mean (d,) (see ``update_regions``).
    """
    n = mean.shape[0]
    R, model, wm, wc, scale, reference_variance, nis_gate, _, _ = unpack(constants, vectors, n)
    whole_window = constants[BOUNDED] != 0.0
    nh = chain_means.shape[1]
    h = nh // n
    chains = chain_means.shape[0] + 1
    m = 2 * n + 1
    counter = np.zeros(1, dtype=np.int64)
    heads, heads_mean, factors, status = _factor_heads(chain_means, chain_covs, mean, cov, reference_variance,
                                                       counter)
    if status != OK:
        return (mean.copy(), cov.copy(), math.nan, math.nan, chain_means.copy(), chain_covs.copy(), length,
                measurements.copy(), status, counter[0])
    sigma = np.empty((n, chains * m))
    for c in range(chains):
        sigma[:, c * m:(c + 1) * m] = sigma_points(heads_mean[c], factors[c], scale)
    images, status = propagate(sigma, torque, dt, model)
    if status != OK:
        return (mean.copy(), cov.copy(), math.nan, math.nan, chain_means.copy(), chain_covs.copy(), length,
                measurements.copy(), status, counter[0])
    new_means, new_covs = _advance_chains(chain_means, chain_covs, heads, factors, images, wm, wc, process_cov,
                                          scale)
    window_length = min(length + 1, h)
    new_measurements = np.empty_like(measurements)
    new_measurements[:h - 1] = measurements[1:]
    new_measurements[h - 1, 0] = y
    filtered_mean, filtered_cov, nis, innovation, status = _update_window(
        new_means[0], new_covs[0], new_measurements, window_length, n, R, reference_variance, nis_gate,
        whole_window, update_out, counter)
    first = 1 if window_length == h else 0
    return (filtered_mean, filtered_cov, nis, innovation, new_means[first:].copy(),
            new_covs[first:].copy(), window_length, new_measurements, status, counter[0])


@njit(cache=True)
def _factor_heads(chain_means, chain_covs, mean, cov, reference_variance, counter):
    """The chains' newest blocks (the open chains' heads and the current estimate for the new chain), each
    factored (repaired where needed): (heads as used, their means, factors, status)."""
    n = mean.shape[0]
    nh = chain_means.shape[1]
    chains = chain_means.shape[0] + 1
    heads = np.empty((chains, n, n))
    heads_mean = np.empty((chains, n))
    for c in range(chains - 1):
        heads[c] = chain_covs[c, nh - n:, nh - n:]
        heads_mean[c] = chain_means[c, nh - n:]
    heads[chains - 1] = cov
    heads_mean[chains - 1] = mean
    factors = np.empty((chains, n, n))
    status = OK
    for c in range(chains):
        block = heads[c].copy()
        status = factor_or_repair(block, reference_variance, factors[c], counter)
        heads[c] = block
        if status != OK:
            break
    return heads, heads_mean, factors, status


@njit(cache=True)
def _advance_chains(chain_means, chain_covs, heads, factors, images, wm, wc, process_cov, scale):
    """Every chain one sample on: its window shifted by a block, the new block's moments from its sigma-point
    images and, for the open chains, its cross-covariances by regression on the previous block."""
    n = heads.shape[1]
    nh = chain_means.shape[1]
    chains = chain_means.shape[0] + 1
    m = 2 * n + 1
    new_means = np.zeros((chains, nh))
    new_covs = np.zeros((chains, nh, nh))
    for c in range(chains):
        block_images = images[:, c * m:(c + 1) * m].copy()
        means_next, block_cov = weighted_moments(block_images, wm, wc, process_cov)
        if c < chains - 1:
            new_means[c, :nh - n] = chain_means[c, n:]
            new_covs[c, :nh - n, :nh - n] = chain_covs[c, n:, n:]
            new_covs[c, nh - 2 * n:nh - n, nh - 2 * n:nh - n] = heads[c]   # the block as used (maybe repaired)
            # Regression on the previous block: A = D L^-1 / (2s); S[i, j] = A S[i-1, j] for all j < i.
            slope = regression_slope(block_images, factors[c], scale)
            previous_rows = new_covs[c, nh - 2 * n:nh - n, :nh - n].copy()
            rows = matmul(slope, previous_rows)
            new_covs[c, nh - n:, :nh - n] = rows
            new_covs[c, :nh - n, nh - n:] = rows.T
        new_covs[c, nh - n:, nh - n:] = block_cov
        new_means[c, nh - n:] = means_next
    return new_means, new_covs


@njit(cache=True)
def _update_window(chain_mean, chain_cov, measurements, window_length, n, R, reference_variance, nis_gate,
                   whole_window, update_out, counter):
    """The oldest chain's window (its last ``window_length`` blocks) updated by the linear measurements of each
    block's first state: (filtered mean of the newest block, its cov, nis, innovation, status). The update's
    pieces go into ``update_out`` (see ``rukf_step``)."""
    nh = chain_mean.shape[0]
    h = measurements.shape[0]
    d = n * window_length
    M = chain_mean[nh - d:].copy()
    S = chain_cov[nh - d:, nh - d:].copy()
    # Linear measurement of the first state of every block: rows 0, n, 2n, ... of the window.
    cov_yx = np.empty((window_length, d))
    for a in range(window_length):
        cov_yx[a] = S[a * n]
    cov_yy = np.empty((window_length, window_length))
    for a in range(window_length):
        for b in range(window_length):
            cov_yy[a, b] = cov_yx[a, b * n] + (R if a == b else 0.0)
    factor_yy = np.empty((window_length, window_length))
    status = factor_or_repair(cov_yy, reference_variance, factor_yy, counter)
    solved = np.empty((window_length, d + 1))
    for a in range(window_length):
        solved[a, :d] = cov_yx[a]
        solved[a, d] = measurements[h - window_length + a, 0] - M[a * n]
    solve_lower_into(factor_yy, solved)
    white = solved[:, d].copy()
    newest = white[window_length - 1]
    nis = newest * newest
    if status == OK and not nis <= nis_gate:
        status = GATED
    gain_newest = solved[:, d - n:d]
    filtered_mean = M[d - n:].copy()
    for i in range(n):
        t = 0.0
        for a in range(window_length):
            t += white[a] * gain_newest[a, i]
        filtered_mean[i] += t
    filtered_cov = minus_gram(S[d - n:, d - n:], gain_newest)
    window_mean = np.zeros(d)
    if whole_window:
        for j in range(d):
            t = 0.0
            for a in range(window_length):
                t += white[a] * solved[a, j]
            window_mean[j] = M[j] + t
    innovation = factor_yy[window_length - 1, window_length - 1] * newest
    filtered_cov = symmetrised(filtered_cov)
    if status == OK:
        status = publishable(filtered_mean, filtered_cov, reference_variance, counter)
    o = 0
    for values in (M, S.ravel(), cov_yx.ravel(), factor_yy.ravel(), white, window_mean):
        update_out[o:o + values.size] = values
        o += values.size
    return filtered_mean, filtered_cov, nis, innovation, status


def update_regions(buffer, n: int, length: int) -> tuple:
    """Views (M, S, P_yx, factor of P_yy, white, window mean) of a ``rukf_step`` update buffer for a window of
    ``length`` samples."""
    d = n * length
    views, o = [], 0
    for rows, columns in ((d, 0), (d, d), (length, d), (length, length), (length, 0), (d, 0)):
        size = rows * (columns or 1)
        views.append(buffer[o:o + size].reshape((rows, columns) if columns else (rows,)))
        o += size
    return tuple(views)


@njit(cache=True)
def condition_window(prior_mean, prior_cov, slopes, image_means, points, noises, measurements, R,
                     reference_variance, counter):
    """The window x[s..k] (L + 1 blocks) under its linearised transitions, conditioned on its measurements of the
    first state (``IteratedWindowUKF._condition`` in its batch form): joint prior mean (d,) and covariance (d, d),
    d = n (L + 1), built block by block (S[i, j] = S[i, j-1] A_j^T, S[j, j] = A_j S[j-1, j] + N_j), and the
    solved system ``L_yy^-1 [P_yx, e]`` (L, d + 1) with L_yy the factor of P_yy. Returns (prior mean, prior cov,
    solved, status)."""
    length, n, _ = slopes.shape
    d = n * (length + 1)
    mean = np.empty(d)
    cov = np.zeros((d, d))
    mean[:n] = prior_mean
    cov[:n, :n] = prior_cov
    for j in range(1, length + 1):
        A = slopes[j - 1]
        previous = mean[(j - 1) * n:j * n]
        offset = image_means[j - 1] - matvec(A, points[j - 1])
        mean[j * n:(j + 1) * n] = offset + matvec(A, previous)
        # cov(x_i, x_j) = cov(x_i, x_{j-1}) A^T for every earlier block i, then var(x_j) = A cov(x_{j-1}, x_j) + N.
        cross = matmul_transposed(cov[:j * n, (j - 1) * n:j * n], A)
        cov[:j * n, j * n:(j + 1) * n] = cross
        cov[j * n:(j + 1) * n, :j * n] = cross.T
        cov[j * n:(j + 1) * n, j * n:(j + 1) * n] = matmul(A, cross[(j - 1) * n:j * n]) + noises[j - 1]
    cov_yy = np.empty((length, length))
    solved = np.empty((length, d + 1))
    for a in range(length):
        row = (a + 1) * n
        solved[a, :d] = cov[row]
        solved[a, d] = measurements[a, 0] - mean[row]
        for b in range(length):
            cov_yy[a, b] = cov[row, (b + 1) * n] + (R if a == b else 0.0)
    factor_yy = np.empty((length, length))
    status = factor_or_repair(cov_yy, reference_variance, factor_yy, counter)
    solve_lower_into(factor_yy, solved)
    return mean, cov, solved, status


@njit(cache=True)
def conditioned_blocks(mean, cov, solved, n):
    """Smoothed marginals of every block: means (L + 1, n), covariances (L + 1, n, n) (not symmetrised)."""
    length = solved.shape[0]
    d = mean.shape[0]
    blocks = d // n
    white = solved[:, d]
    means = np.empty((blocks, n))
    covs = np.empty((blocks, n, n))
    for j in range(blocks):
        gain = solved[:, j * n:(j + 1) * n]
        for i in range(n):
            t = 0.0
            for a in range(length):
                t += white[a] * gain[a, i]
            means[j, i] = mean[j * n + i] + t
        covs[j] = minus_gram(cov[j * n:(j + 1) * n, j * n:(j + 1) * n], gain)
    return means, covs


@njit(cache=True)
def relinearise(means, covs, step_covs, torques, dts, batch_dt, model, wm, wc0, scale, reference_variance,
                counter):
    """Every transition's SLR at the smoothed marginal of x[j-1] (``IteratedWindowUKF._relinearise``): slopes
    (L, n, n), image means (L, n), noises Lambda + Q (L, n, n), status. Every block is factored (the newest too, as
    the reference does, so repairs are counted alike); with ``batch_dt`` every transition uses the newest
    interval when all agree to 1e-9 (``batch_motor_inputs``)."""
    blocks, n = means.shape
    length = blocks - 1
    m = 2 * n + 1
    factors = np.empty((blocks, n, n))
    for j in range(blocks):
        block = covs[j].copy()
        status = factor_or_repair(block, reference_variance, factors[j], counter)
        if status != OK:
            return np.empty((0, n, n)), np.empty((0, n)), np.empty((0, n, n)), status
    newest_dt = dts[length - 1]
    same = batch_dt and length > 1
    if same:
        for j in range(length):
            if abs(dts[j] - newest_dt) > 1e-9 * newest_dt:
                same = False
    slopes = np.empty((length, n, n))
    image_means = np.empty((length, n))
    noises = np.empty((length, n, n))
    images = np.empty((n, m))
    for j in range(length):
        sigma = sigma_points(means[j], factors[j], scale)
        status = propagate_into(sigma, 0, m, torques[j], newest_dt if same else dts[j], model, images)
        if status != OK:
            return np.empty((0, n, n)), np.empty((0, n)), np.empty((0, n, n)), status
        slope, image_mean, residual = regression(images, factors[j], scale, wm, wc0)
        slopes[j] = slope
        image_means[j] = image_mean
        noises[j] = residual + step_covs[j]
    return slopes, image_means, noises, OK


# The iterated filter's window state lives in one flat buffer per step (two, alternating: the kernel reads one
# and writes the other, so a step allocates nothing for it and returns no array but the estimate). Regions, for
# capacity h (the horizon) and n states, each C-contiguous so that its first L rows are too:
WINDOW_REGIONS = ('prior_mean', 'prior_cov', 'slopes', 'noises', 'step_covs', 'image_means', 'points', 'torques',
                  'dts', 'measurements')


def window_shapes(n: int, h: int) -> tuple:
    """Shapes of the buffer's regions, in ``WINDOW_REGIONS`` order (the first axis of the last eight is the
    window sample)."""
    return ((n,), (n, n), (h, n, n), (h, n, n), (h, n, n), (h, n), (h, n), (h,), (h,), (h, 1))


@njit(cache=True)
def _regions(buffer, n, h):
    """Views of the regions of a window buffer (see ``WINDOW_REGIONS``)."""
    nn = n * n
    o = 0
    prior_mean = buffer[o:o + n]
    o += n
    prior_cov = buffer[o:o + nn].reshape((n, n))
    o += nn
    slopes = buffer[o:o + h * nn].reshape((h, n, n))
    o += h * nn
    noises = buffer[o:o + h * nn].reshape((h, n, n))
    o += h * nn
    step_covs = buffer[o:o + h * nn].reshape((h, n, n))
    o += h * nn
    image_means = buffer[o:o + h * n].reshape((h, n))
    o += h * n
    points = buffer[o:o + h * n].reshape((h, n))
    o += h * n
    torques = buffer[o:o + h]
    o += h
    dts = buffer[o:o + h]
    o += h
    measurements = buffer[o:o + h].reshape((h, 1))
    return prior_mean, prior_cov, slopes, noises, step_covs, image_means, points, torques, dts, measurements


@njit(cache=True)
def irukf_step(mean, cov, source, target, length, window_out, process_cov, torque, dt, y, constants, vectors):
    """One step of the iterated window UKF (``IteratedWindowUKF.step``) with a linear measurement of the first
    state. ``source``: the window buffer after the previous step, holding ``length`` samples (the arrival prior;
    per transition its SLR slope, noise Lambda + Q, the step's Q, image mean, linearisation point, torque,
    interval; the measurements); ``target``: where the new window is written (unchanged on a refused step).

    Returns (mean (n,), cov (n, n), nis, innovation, new length, needs_projection, status, repairs). With bounds the
    last pass conditions the whole window; when its mean leaves them (tiled), ``needs_projection`` is set and
    ``window_out`` (n h + (n h)^2) holds the window's stacked means (nL,) and joint covariance (nL, nL) for the
    projection (done by the caller, as the reference's ``project_mean``).
    """
    n = mean.shape[0]
    R, model, wm, wc, scale, reference_variance, nis_gate, lower, upper = unpack(constants, vectors, n)
    horizon, iterations = int(constants[HORIZON]), int(constants[ITERATIONS])
    batch_dt, bounded = constants[BATCH_DT] != 0.0, constants[BOUNDED] != 0.0
    counter = np.zeros(1, dtype=np.int64)
    # 1. Slide: the oldest sample leaves; the arrival prior takes its Kalman step.
    arrival_mean, arrival_cov, first, status = _slide(source, n, horizon, length, R, reference_variance, counter)
    if status != OK:
        return mean.copy(), cov.copy(), math.nan, math.nan, length, False, status, counter[0]
    kept = length - first
    new_length = kept + 1
    # 2. The new sample: SLR of F at the current estimate, the UKF's update (and the gate).
    slope, mean_pred, residual, new_mean, new_cov, nis, innovation, status = _new_sample(
        mean, cov, process_cov, torque, dt, y, model, wm, wc, scale, R, reference_variance, nis_gate, counter)
    if status != OK:
        return mean.copy(), cov.copy(), nis, innovation, length, False, status, counter[0]
    _write_window(source, target, n, horizon, first, length, arrival_mean, arrival_cov, slope, residual,
                  process_cov, mean_pred, mean, torque, dt, y)
    # 3. Further passes: condition the window, relinearise at its smoothed marginals, condition again.
    (_, _, slopes_w, noises_w, step_covs_w, image_means_w, points_w, torques_w, dts_w,
     measurements_w) = _regions(target, n, horizon)
    slopes_l, noises_l, image_means_l = slopes_w[:new_length], noises_w[:new_length], image_means_w[:new_length]
    points_l, measurements_l = points_w[:new_length], measurements_w[:new_length]
    conditioned = False
    for _ in range(iterations - 1):
        joint_mean, joint_cov, solved, status = condition_window(arrival_mean, arrival_cov, slopes_l, image_means_l,
                                                                 points_l, noises_l, measurements_l, R,
                                                                 reference_variance, counter)
        if status == OK:
            means, covs = conditioned_blocks(joint_mean, joint_cov, solved, n)
            new_slopes, new_image_means, new_noises, status = relinearise(
                means, covs, step_covs_w[:new_length], torques_w[:new_length], dts_w[:new_length], batch_dt, model,
                wm, wc[0], scale, reference_variance, counter)
        if status != OK:
            return mean.copy(), cov.copy(), nis, innovation, length, False, status, counter[0]
        slopes_l[:] = new_slopes
        noises_l[:] = new_noises
        image_means_l[:] = new_image_means
        points_l[:] = means[:new_length]
        conditioned = True
    needs_projection = False
    if conditioned or bounded:
        joint_mean, joint_cov, solved, status = condition_window(arrival_mean, arrival_cov, slopes_l, image_means_l,
                                                                 points_l, noises_l, measurements_l, R,
                                                                 reference_variance, counter)
        if status != OK:
            return mean.copy(), cov.copy(), nis, innovation, length, False, status, counter[0]
        new_mean, new_cov, needs_projection = _window_estimate(joint_mean, joint_cov, solved, n, horizon, bounded,
                                                               lower, upper, window_out)
    new_cov = symmetrised(new_cov)
    status = publishable(new_mean, new_cov, reference_variance, counter)
    if status != OK:
        return mean.copy(), cov.copy(), nis, innovation, length, False, status, counter[0]
    return new_mean, new_cov, nis, innovation, new_length, needs_projection, OK, counter[0]


@njit(cache=True)
def _slide(source, n, horizon, length, R, reference_variance, counter):
    """The arrival prior after the oldest sample leaves a full window (its Kalman step), else as it was:
    (mean, cov, index of the first sample kept, status)."""
    prior_mean, prior_cov, slopes, noises, _, image_means, points, _, _, measurements = _regions(source, n, horizon)
    arrival_mean = prior_mean.copy()
    arrival_cov = prior_cov.copy()
    if length != horizon:
        return arrival_mean, arrival_cov, 0, OK
    A = slopes[0]
    mean_pred = image_means[0] + matvec(A, arrival_mean - points[0])
    cov_pred = matmul_transposed(matmul(A, arrival_cov), A) + noises[0]
    arrival_mean, slide_cov, _, _, status = scalar_update(mean_pred, cov_pred, measurements[0, 0], R,
                                                          reference_variance, counter)
    if status != OK:
        return arrival_mean, arrival_cov, 1, status
    return arrival_mean, symmetrised(slide_cov), 1, OK


@njit(cache=True)
def _new_sample(mean, cov, process_cov, torque, dt, y, model, wm, wc, scale, R, reference_variance, nis_gate,
                counter):
    """The new sample's transition (SLR of F at the current estimate) and the UKF's update with its gate:
    (slope, image mean, residual cov, updated mean, updated cov, nis, innovation, status)."""
    n = mean.shape[0]
    work = cov.copy()
    factor = np.empty((n, n))
    status = factor_or_repair(work, reference_variance, factor, counter)
    images = np.empty((n, 2 * n + 1))
    if status == OK:
        images, status = propagate(sigma_points(mean, factor, scale), torque, dt, model)
    if status != OK:
        empty = np.empty((0, 0))
        return empty, np.empty(0), empty, mean, cov, math.nan, math.nan, status
    slope, mean_pred, residual = regression(images, factor, scale, wm, wc[0])
    _, cov_pred = weighted_moments(images, wm, wc, process_cov)
    new_mean, new_cov, nis, innovation, status = scalar_update(mean_pred, cov_pred, y, R, reference_variance, counter)
    if status == OK and not nis <= nis_gate:
        status = GATED
    return slope, mean_pred, residual, new_mean, new_cov, nis, innovation, status


@njit(cache=True)
def _write_window(source, target, n, horizon, first, length, arrival_mean, arrival_cov, slope, residual, process_cov,
                  mean_pred, point, torque, dt, y):
    """The new window into ``target``: the samples kept from ``source`` (from ``first``), then the new one."""
    (_, _, slopes, noises, step_covs, image_means, points, torques, dts,
     measurements) = _regions(source, n, horizon)
    (out_prior_mean, out_prior_cov, slopes_w, noises_w, step_covs_w, image_means_w, points_w, torques_w, dts_w,
     measurements_w) = _regions(target, n, horizon)
    kept = length - first
    slopes_w[:kept] = slopes[first:length]
    noises_w[:kept] = noises[first:length]
    step_covs_w[:kept] = step_covs[first:length]
    image_means_w[:kept] = image_means[first:length]
    points_w[:kept] = points[first:length]
    torques_w[:kept] = torques[first:length]
    dts_w[:kept] = dts[first:length]
    measurements_w[:kept] = measurements[first:length]
    slopes_w[kept] = slope
    noises_w[kept] = residual + process_cov
    step_covs_w[kept] = process_cov
    image_means_w[kept] = mean_pred
    points_w[kept] = point
    torques_w[kept] = torque
    dts_w[kept] = dt
    measurements_w[kept, 0] = y
    out_prior_mean[:] = arrival_mean
    out_prior_cov[:, :] = arrival_cov


@njit(cache=True)
def _window_estimate(joint_mean, joint_cov, solved, n, horizon, bounded, lower, upper, window_out):
    """The newest block of the conditioned window: (mean, cov (not symmetrised), needs_projection). With bounds
    the whole window's mean goes into ``window_out`` and, when it leaves them, its covariance after it."""
    d = joint_mean.shape[0]
    new_length = solved.shape[0]
    white = solved[:, d]
    gain_newest = solved[:, d - n:d]
    new_cov = minus_gram(joint_cov[d - n:, d - n:], gain_newest)
    needs_projection = False
    if not bounded:
        new_mean = joint_mean[d - n:].copy()
        for i in range(n):
            t = 0.0
            for a in range(new_length):
                t += white[a] * gain_newest[a, i]
            new_mean[i] += t
        return new_mean, new_cov, needs_projection
    window_means = window_out[:d - n]
    window_means[:] = joint_mean[n:]
    for j in range(d - n):
        t = 0.0
        for a in range(new_length):
            t += white[a] * solved[a, n + j]
        window_means[j] += t
    new_mean = window_means[d - 2 * n:].copy()
    for j in range(d - n):
        bound = j % n
        if window_means[j] < lower[bound] or window_means[j] > upper[bound]:
            needs_projection = True
    if needs_projection:
        gain = solved[:, n:d]
        offset = n * horizon
        window_out[offset:offset + (d - n) * (d - n)].reshape((d - n, d - n))[:, :] = symmetrised(
            minus_gram(joint_cov[n:, n:], gain))
    return new_mean, new_cov, needs_projection


@njit(cache=True)
def published_row(mean, cov, omega_s, log_omega_s):
    """The 12 published numbers of an estimate (``friction_estimator.ESTIMATE_COLUMNS``): theta, omega, friction
    torque, their stds, alpha0..2 and their stds. As ``FrictionEstimator.step_values`` with
    ``stribeck_torque`` and ``friction_torque_std``; ``omega_s`` is the fixed setting, or read from the estimate
    (exp of log omega_s, clipped as F reads it) with ``log_omega_s``."""
    if log_omega_s:
        omega_s = math.exp(min(max(mean[5], -LOG_OMEGA_S_LIMIT), LOG_OMEGA_S_LIMIT))
    row = np.empty(12)
    std = np.empty(5)
    for i in range(5):
        std[i] = math.sqrt(max(cov[i, i], 0.0))
    omega, a0, a1, a2 = mean[1], mean[2], mean[3], mean[4]
    if omega == 0.0:
        torque = 0.0
    else:
        r = omega / omega_s
        magnitude = a0 + a1 * math.exp(-r * r)
        torque = (magnitude if omega > 0.0 else -magnitude) + a2 * omega
    # friction_torque_std: first order in [omega, alpha] plus the wrong-sign chance near omega = 0.
    sign = 1.0 if omega > 0 else (-1.0 if omega < 0 else 0.0)
    r = omega / omega_s
    bump = math.exp(-(r * r))
    grad = np.array([sign * a1 * bump * (-2.0 * omega / (omega_s * omega_s)) + a2, sign, sign * bump, omega])
    var = 0.0
    for i in range(4):
        t = 0.0
        for j in range(4):
            t += cov[1 + i, 1 + j] * grad[j]
        var += grad[i] * t
    var_omega = max(cov[1, 1], 0.0)
    if var_omega > 0.0:
        p_wrong = 0.5 * math.erfc(abs(omega) / math.sqrt(2.0 * var_omega))
        if p_wrong > 0.0:
            jump = 2.0 * (a0 + a1)
            var += p_wrong * (1.0 - p_wrong) * (jump * jump)
    row[0], row[1], row[2], row[3], row[4] = mean[0], omega, torque, std[0], std[1]
    row[5] = math.inf if math.isnan(var) else math.sqrt(max(var, 0.0))
    row[6], row[7], row[8] = a0, a1, a2
    row[9], row[10], row[11] = std[2], std[3], std[4]
    return row
