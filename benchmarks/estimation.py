"""Per-step cost of this UKF, the paper's RUKF, the iterated RUKF and filterpy's UKF on the same nonlinear
n = 5 model and data.

    python -m benchmarks.run estimation          # full run
    python -m benchmarks.run estimation --quick  # smoke run

Model A (the targets are stated on it): a DC motor with smooth (tanh-regularised) Stribeck friction,
state ``[theta, omega, alpha0, alpha1, alpha2]``, torque input, encoder angle measured. Model B: the
project's Filippov process model (``rukf_ros.dynamics.MotorProcessModel``), which the closed loop uses.
The same vectorised ``fx``/``hx`` serve all three filters; filterpy calls them once per sigma point through
a thin wrapper, which is how filterpy is used and part of its cost. The implementations run interleaved,
best of several repeats, so that load from other processes hits them alike; BLAS is limited to one thread
(``limit_blas_threads``), as the nodes and the experiment runner do. Prints microseconds per step and the
target ratios: RUKF(h=4)/filterpy <= 1, UKF/filterpy <= 0.2, RUKF(h=16) < 2 ms; iterated RUKF (IRUKF, the
window's inputs batched into one fx call per pass) h=4: M=1 <= 1.5x and M=3 <= 3x the paper RUKF h=4,
h=16 M=3 < 2 ms. Rows ending in ", H" run
the same filter with ``measurement_matrix=H`` (the angle row) instead of ``hx`` (closed-form linear
measurement update); "H / hx" is their ratio to the row with ``hx``, measured in the same run.
The bounds rows run each filter (linear measurement, as the friction estimator uses it) with and without
``bounds`` alpha0..2 >= -10, which no estimate reaches: the cost of the bound handling when no bound is
active (target <= 1.2x).
"""
import time

import numpy as np

from rukf_ros.estimation import IteratedWindowUKF, RecedingHorizonUKF, UnscentedKalmanFilter
from rukf_ros.estimation.blas_threads import limit_blas_threads
from rukf_ros.estimation.constraints import Bounds

DT = 1e-3
INERTIA = 0.01
OMEGA_S = 2.4
SIGN_WIDTH = 0.01  # rad/s: width of the tanh that stands in for sign(omega)
TRUE_ALPHA = np.array([0.3, 0.2, 0.02])
HORIZONS = (1, 2, 4, 8, 16)
# Both models measure the angle, y = H x: the filters' closed-form linear update gets this H.
ANGLE_ROW = np.array([[1.0, 0.0, 0.0, 0.0, 0.0]])
LINEAR_HORIZONS = (4,)
# (h, M) of the iterated RUKF rows.
ITERATED = ((4, 1), (4, 2), (4, 3), (16, 3))


def batch_torques(us, m):
    """The window's torques (floats) as one per-column array: both models broadcast a torque array."""
    return np.repeat(np.asarray(us, dtype=float), m)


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
    """Torques (steps,) and encoder-like angles (steps, 1) from model A with the true parameters."""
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


def _ours(cls, fx, hx, ys, torques, **extra):
    """Per-step time (s); ``hx=None`` gives the filter the linear ``measurement_matrix=ANGLE_ROW`` instead."""
    Q, R, x0, P0 = _noise()
    measurement = dict(hx=hx) if hx is not None else dict(measurement_matrix=ANGLE_ROW)
    filt = cls(fx=fx, Q=Q, R=R, x0=x0, P0=P0, **measurement, **extra)
    start = time.perf_counter()
    for k in range(len(ys)):
        filt.step(ys[k], float(torques[k]))
    return (time.perf_counter() - start) / len(ys)


def _filterpy(fx, hx, ys, torques):
    from filterpy.kalman import MerweScaledSigmaPoints
    from filterpy.kalman import UnscentedKalmanFilter as FilterpyUKF
    Q, R, x0, P0 = _noise()

    def fx_point(x, dt, torque):  # filterpy calls fx once per sigma point, x (5,)
        return fx(x[:, None], torque)[:, 0]

    def hx_point(x):
        return hx(x[:, None])[:, 0]

    ukf = FilterpyUKF(dim_x=5, dim_z=1, dt=DT, hx=hx_point, fx=fx_point,
                      points=MerweScaledSigmaPoints(5, alpha=1.0, beta=2.0, kappa=0.0))
    ukf.x, ukf.P, ukf.Q, ukf.R = x0.copy(), P0.copy(), Q.copy(), R.copy()
    start = time.perf_counter()
    for k in range(len(ys)):
        ukf.predict(torque=float(torques[k]))
        ukf.update(ys[k])
    return (time.perf_counter() - start) / len(ys)


def _measure(fx, hx, ys, torques, repeats):
    """Best per-step time (s) of each implementation, run interleaved."""
    runs = {'filterpy UKF': lambda: _filterpy(fx, hx, ys, torques),
            'rukf_ros UKF': lambda: _ours(UnscentedKalmanFilter, fx, hx, ys, torques)}
    for h in HORIZONS:
        runs[f'rukf_ros RUKF h={h}'] = (lambda h=h: _ours(RecedingHorizonUKF, fx, hx, ys, torques, horizon=h))
    # The same filters told that the measurement is linear (measurement_matrix=H, closed-form update).
    runs['rukf_ros UKF, H'] = lambda: _ours(UnscentedKalmanFilter, fx, None, ys, torques)
    for h in LINEAR_HORIZONS:
        runs[f'rukf_ros RUKF h={h}, H'] = (lambda h=h: _ours(RecedingHorizonUKF, fx, None, ys, torques, horizon=h))
    for h, M in ITERATED:
        runs[f'rukf_ros IRUKF h={h} M={M}'] = (lambda h=h, M=M: _ours(
            IteratedWindowUKF, fx, hx, ys, torques, horizon=h, iterations=M, input_batch=batch_torques))
    runs['rukf_ros IRUKF h=4 M=2, H'] = lambda: _ours(IteratedWindowUKF, fx, None, ys, torques, horizon=4,
                                                      iterations=2, input_batch=batch_torques)
    best = {name: float('inf') for name in runs}
    for _ in range(repeats):
        for name, run_once in runs.items():
            best[name] = min(best[name], run_once())
    return best


def _measure_bounds(fx, ys, torques, repeats):
    """Best per-step time (s) of each filter with (inactive) bounds and without, run interleaved."""
    inactive = Bounds.on(5, lower={2: -10.0, 3: -10.0, 4: -10.0})
    filters = {'UKF': (UnscentedKalmanFilter, {}),
               'RUKF h=4': (RecedingHorizonUKF, dict(horizon=4)),
               'IRUKF h=4 M=2': (IteratedWindowUKF, dict(horizon=4, iterations=2, input_batch=batch_torques))}
    runs = {}
    for name, (cls, extra) in filters.items():
        runs[(name, False)] = lambda cls=cls, extra=extra: _ours(cls, fx, None, ys, torques, **extra)
        runs[(name, True)] = lambda cls=cls, extra=extra: _ours(cls, fx, None, ys, torques, bounds=inactive,
                                                                **extra)
    best = {key: float('inf') for key in runs}
    for _ in range(repeats):
        for key, run_once in runs.items():
            best[key] = min(best[key], run_once())
    return filters, best


def _print_bounds(fx, ys, torques, repeats):
    filters, best = _measure_bounds(fx, ys, torques, repeats)
    print('\nbounds alpha >= -10 (never active), linear measurement H')
    print(f'{"filter":<28}{"us/step":>10}{"bounds us":>11}{"ratio":>8}')
    for name in filters:
        plain, bounded = best[(name, False)], best[(name, True)]
        print(f'{name:<28}{plain * 1e6:>10.1f}{bounded * 1e6:>11.1f}{bounded / plain:>8.3f}')
    print('target: ratio <= 1.2')


def _print_table(title, best):
    base = best['filterpy UKF']
    print(f'\n{title}')
    print(f'{"implementation":<28}{"us/step":>10}{"/ filterpy":>12}{"H / hx":>10}')
    for name, cost in best.items():
        with_hx = best.get(name[:-len(', H')]) if name.endswith(', H') else None
        versus_hx = f'{cost / with_hx:>10.3f}' if with_hx else ''
        print(f'{name:<28}{cost * 1e6:>10.1f}{cost / base:>12.3f}{versus_hx}')
    paper = best['rukf_ros RUKF h=4']
    print(f'IRUKF targets: h=4 M=1 / RUKF h=4 = {best["rukf_ros IRUKF h=4 M=1"] / paper:.2f} (<= 1.5); '
          f'M=3 / RUKF h=4 = {best["rukf_ros IRUKF h=4 M=3"] / paper:.2f} (<= 3); '
          f'h=16 M=3 = {best["rukf_ros IRUKF h=16 M=3"] * 1e6:.0f} us (< 2000)')


def _process_model():
    try:
        from rukf_ros.dynamics.process_model import MotorProcessModel
    except ImportError:
        return None
    return MotorProcessModel(J=INERTIA, omega_s=OMEGA_S, dt=DT)


def run(quick: bool) -> None:
    limit_blas_threads(1)
    steps = 200 if quick else 1500
    repeats = 2 if quick else 5
    ys, torques = _data(steps)
    _measure(motor_fx, motor_hx, ys[:50], torques[:50], 1)  # warm-up: imports, caches, page faults
    best = _measure(motor_fx, motor_hx, ys, torques, repeats)
    print(f'{steps} steps per run, best of {repeats} interleaved runs; n = 5, p = 1')
    _print_table('model A: smooth-friction motor (tanh), Euler step', best)
    fp = best['filterpy UKF']
    print(f'targets: RUKF(h=4)/filterpy = {best["rukf_ros RUKF h=4"] / fp:.3f} (<= 1.0); '
          f'UKF/filterpy = {best["rukf_ros UKF"] / fp:.3f} (<= 0.2); '
          f'RUKF(h=16) = {best["rukf_ros RUKF h=16"] * 1e6:.0f} us (< 2000)')
    _print_bounds(motor_fx, ys, torques, repeats)

    model = _process_model()
    if model is None:
        print('\nmodel B: rukf_ros.dynamics.MotorProcessModel not available')
        return
    best_b = _measure(model, model.measure, ys, torques, max(1, repeats // 2))
    _print_table('model B: rukf_ros.dynamics.MotorProcessModel (Filippov, as in the closed loop)', best_b)
