"""The motor process model F of ``rukf_ros.dynamics.process_model.MotorProcessModel``, compiled, column by column.

One Euler step (split into ``ceil(dt / max_substep)`` substeps) of the Filippov field of J dw/dt = u - F_f(w)
with each column's own friction parameters: off the sliding band ``|omega| < eps`` (eq. 6) the sign rule; on it
the eq. (11) weight clipped to [0, 1], a repelling surface (s < 0) keeping its side's field, and sliding columns
taken onto omega = 0 in the substep. The reference's docstring gives the reasoning; this transcription keeps its
order of operations, so the band and sliding decisions are the same.

``model`` is the tuple ``(J, max_substep, neg_inv_ws2, iw, log_omega_s)`` built by :func:`model_constants`:
``iw`` the row of omega (1 with an angle state, 0 in the paper's layout), ``log_omega_s`` whether row 5 holds
log omega_s (each column then reads its own Stribeck velocity).
"""
import math

import numpy as np
from numba import njit

from rukf_ros.dynamics.process_model import LOG_OMEGA_S_LIMIT

from .algebra import IMAGE_NOT_FINITE, OK, STATE_NOT_FINITE


def model_constants(model) -> tuple:
    """The kernel's view of a ``MotorProcessModel``: (J, max_substep, -1 / omega_s^2, row of omega, whether
    log omega_s is a state)."""
    inv_ws = 1.0 / model.omega_s
    return (float(model.J), float(model.max_substep), -inv_ws * inv_ws, 1 if model.state_names[0] == 'theta' else 0,
            bool(model.estimates_omega_s))


@njit(cache=True)
def substeps(dt, max_substep):
    """(number of substeps, substep h) of a step ``dt``, as the reference computes them."""
    steps = max(1, math.ceil(dt / max_substep - 1e-9))
    return steps, dt / steps


@njit(cache=True)
def propagate_into(sigma, first, count, torque, dt, model, out):
    """F of the columns ``first .. first + count`` of ``sigma`` (n, m) under ``torque`` over ``dt`` into the same
    columns of ``out``; returns a status (a non-finite column or image)."""
    J, max_substep, fixed_neg_inv_ws2, iw, log_omega_s = model
    n = sigma.shape[0]
    for c in range(first, first + count):
        for r in range(n):
            if not math.isfinite(sigma[r, c]):
                return STATE_NOT_FINITE
    for c in range(first, first + count):
        for r in range(n):
            out[r, c] = sigma[r, c]
    if dt == 0.0:
        return OK
    steps, h = substeps(dt, max_substep)
    h_over_J = h / J
    abs_torque = abs(torque)
    has_theta = iw == 1
    for c in range(first, first + count):
        a0 = sigma[iw + 1, c]
        a1 = sigma[iw + 2, c]
        a2 = sigma[iw + 3, c]
        if log_omega_s:
            neg_inv_ws2 = -math.exp(-2.0 * min(max(sigma[5, c], -LOG_OMEGA_S_LIMIT), LOG_OMEGA_S_LIMIT))
        else:
            neg_inv_ws2 = fixed_neg_inv_ws2
        eps = (abs_torque + abs(a0 + a1)) * h_over_J
        theta = sigma[0, c]
        omega = sigma[iw, c]
        for _ in range(steps):
            s = a0 + a1 * math.exp(omega * omega * neg_inv_ws2)
            num = torque - a2 * omega + s
            two_s = s + s
            jump_part = two_s if omega > 0.0 else 0.0
            sliding = False
            if abs(omega) < eps:
                if s < 0.0:
                    in_band = jump_part                  # repelling: the field of the column's own side
                else:
                    in_band = min(max(num, 0.0), two_s)
                sliding = in_band == num and s > 0.0
                jump_part = in_band
            delta = (num - jump_part) * h_over_J
            new_omega = delta if sliding else omega + delta
            if has_theta:
                theta = theta + h * omega
            omega = new_omega
        if has_theta:
            out[0, c] = theta
        out[iw, c] = omega
    for c in range(first, first + count):
        for r in range(n):
            if not math.isfinite(out[r, c]):
                return IMAGE_NOT_FINITE
    return OK


@njit(cache=True)
def propagate(sigma, torque, dt, model):
    """F of every column of ``sigma`` (n, m): ``(images (n, m), status)``."""
    out = np.empty_like(sigma)
    status = propagate_into(sigma, 0, sigma.shape[1], torque, dt, model, out)
    return out, status
