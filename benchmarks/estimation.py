"""Per-step cost of this UKF, this RUKF and filterpy's UKF on the same nonlinear n = 5 model and data.

    python -m benchmarks.run estimation          # full run
    python -m benchmarks.run estimation --quick  # smoke run

Model: a DC motor with smooth (tanh-regularised) Stribeck friction, state
``[theta, omega, alpha0, alpha1, alpha2]``, torque input, encoder angle measured; the same vectorised
``fx``/``hx`` serve all three filters (filterpy calls them once per sigma point through a thin wrapper,
which is how filterpy is used and part of its cost). Prints microseconds per step and the ratios of the
targets: RUKF(h=4)/filterpy <= 1, UKF/filterpy <= 0.2, RUKF(h=16) < 2 ms.
"""
import time

import numpy as np

from rukf_ros.estimation import RecedingHorizonUKF, UnscentedKalmanFilter

DT = 1e-3
INERTIA = 0.01
OMEGA_S = 2.4
SIGN_WIDTH = 0.01  # rad/s: width of the tanh that stands in for sign(omega)
TRUE_ALPHA = np.array([0.3, 0.2, 0.02])


def motor_fx(X, torque):
    """One Euler step of the smooth-friction motor, vectorised: X (5, m), torque float -> (5, m)."""
    theta, omega, a0, a1, a2 = X
    friction = (a0 + a1 * np.exp(-(omega / OMEGA_S) ** 2)) * np.tanh(omega / SIGN_WIDTH) + a2 * omega
    out = X.copy()
    out[0] = theta + DT * omega
    out[1] = omega + DT * (torque - friction) / INERTIA
    return out


def motor_hx(X):
    """Measured angle: X (5, m) -> (1, m)."""
    return X[:1]


def _data(steps, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(steps) * DT
    torques = 0.6 * np.sin(2 * np.pi * 1.0 * t) + 0.05 * rng.standard_normal(steps)
    x = np.concatenate([[0.0, 0.0], TRUE_ALPHA])
    ys = np.empty((steps, 1))
    for k in range(steps):
        x = motor_fx(x[:, None], torques[k])[:, 0]
        ys[k, 0] = x[0] + 1e-4 * rng.standard_normal()
    return ys, torques


def _noise():
    Q = np.diag([1e-10, 1e-4, 1e-8, 1e-8, 1e-10])
    R = np.array([[1e-8]])
    x0 = np.array([0.0, 0.0, 0.25, 0.15, 0.01])
    P0 = np.diag([1e-6, 1e-2, 1e-2, 1e-2, 1e-4])
    return Q, R, x0, P0


def _time_ours(filt, ys, torques):
    start = time.perf_counter()
    for k in range(len(ys)):
        filt.step(ys[k], torques[k])
    return (time.perf_counter() - start) / len(ys)


def _time_filterpy(ys, torques, alpha, beta, kappa):
    from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter as FilterpyUKF
    Q, R, x0, P0 = _noise()
    points = MerweScaledSigmaPoints(5, alpha=alpha, beta=beta, kappa=kappa)

    def fx_point(x, dt, torque):  # filterpy calls fx once per sigma point, x (5,)
        return motor_fx(x[:, None], torque)[:, 0]

    def hx_point(x):
        return motor_hx(x[:, None])[:, 0]

    ukf = FilterpyUKF(dim_x=5, dim_z=1, dt=DT, hx=hx_point, fx=fx_point, points=points)
    ukf.x, ukf.P, ukf.Q, ukf.R = x0.copy(), P0.copy(), Q.copy(), R.copy()
    start = time.perf_counter()
    for k in range(len(ys)):
        ukf.predict(torque=torques[k])
        ukf.update(ys[k])
    return (time.perf_counter() - start) / len(ys)


def _best_of(repeats, fn):
    return min(fn() for _ in range(repeats))


def run(quick: bool) -> None:
    steps = 300 if quick else 2000
    repeats = 1 if quick else 3
    ys, torques = _data(steps)
    Q, R, x0, P0 = _noise()
    kw = dict(fx=motor_fx, hx=motor_hx, Q=Q, R=R, x0=x0, P0=P0, alpha=1.0, beta=2.0, kappa=0.0)

    ukf = _best_of(repeats, lambda: _time_ours(UnscentedKalmanFilter(**kw), ys, torques))
    rukf4 = _best_of(repeats, lambda: _time_ours(RecedingHorizonUKF(horizon=4, **kw), ys, torques))
    filterpy = _best_of(repeats, lambda: _time_filterpy(ys, torques, 1.0, 2.0, 0.0))
    print(f'model: smooth-friction motor, n = 5, p = 1; {steps} steps, best of {repeats}')
    print(f'{"filter":<28}{"us/step":>10}{"/ filterpy":>12}')
    for name, cost in (('filterpy UKF', filterpy), ('rukf_ros UKF', ukf), ('rukf_ros RUKF h=4', rukf4)):
        print(f'{name:<28}{cost * 1e6:>10.1f}{cost / filterpy:>12.3f}')
    print(f'target: RUKF(h=4)/filterpy <= 1.0 -> {rukf4 / filterpy:.3f}; '
          f'UKF/filterpy <= 0.2 -> {ukf / filterpy:.3f}')

    print(f'\n{"RUKF horizon":<28}{"us/step":>10}{"/ UKF":>12}')
    for horizon in (1, 2, 4, 8, 16):
        cost = _best_of(repeats, lambda: _time_ours(RecedingHorizonUKF(horizon=horizon, **kw), ys, torques))
        print(f'{"h = " + str(horizon):<28}{cost * 1e6:>10.1f}{cost / ukf:>12.2f}')
        if horizon == 16:
            print(f'target: h = 16 under 2000 us/step -> {cost * 1e6:.0f} us')
