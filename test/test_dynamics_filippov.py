"""The Filippov integrator against independent event-driven references (scipy.integrate.solve_ivp).

1. The motor with Stribeck friction under a sinusoidal torque, stick and slip: an exact reference that
   switches between slip (+/-) and stick on events; the fixed-step Filippov solution converges to it
   with order ~1, stays on the surface while stuck, and does not chatter like naive Euler with sign().
2. A planar system with two coupled surfaces x1 = 0 and x2 = 0 that slides on each and on their
   corner: an event-driven reference that solves the Filippov convex combination exactly per mode.
"""
import itertools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rukf_ros.dynamics import (
    DiscontinuitySurface,
    FilippovSystem,
    MotorParameters,
    MotorPlant,
    integrate_fixed_step,
    motor_eps_max,
    motor_filippov_system,
)

PARAMS = MotorParameters()
A0, A1, A2 = PARAMS.alpha
STATIC = A0 + A1
J = PARAMS.J
T_END = 4.0


def torque(t):
    return 0.8 * math.sin(2.0 * math.pi * 0.5 * t)


# ---------------------------------------------------------------------------------------------------
# Event-driven reference for the motor
# ---------------------------------------------------------------------------------------------------
def motor_reference(t_end=T_END):
    """Exact stick-slip solution: list of segments (t0, t1, mode, dense) and the stick intervals."""
    def slip_rhs(direction):
        def rhs(t, x):
            w = x[1]
            friction = (A0 + A1 * math.exp(-(w / PARAMS.omega_s) ** 2)) * direction + A2 * w
            return [w, (torque(t) - friction) / J]
        return rhs

    segments, sticks = [], []
    t, x, mode = 0.0, np.array([0.0, 0.0]), 0                  # starts at rest, torque 0: stuck
    while t < t_end - 1e-12:
        if mode == 0:
            def breakaway(t, x):
                return abs(torque(t)) - STATIC
            breakaway.terminal, breakaway.direction = True, 1
            sol = solve_ivp(lambda t, x: [0.0, 0.0], (t, t_end), x, events=breakaway,
                            rtol=1e-12, atol=1e-14, max_step=0.01)
            t1 = sol.t_events[0][0] if sol.t_events[0].size else t_end
            theta = x[0]
            segments.append((t, t1, 0, lambda tt, th=theta: np.array([th + 0.0 * tt, 0.0 * tt])))
            sticks.append((t, t1))
            t, x = t1, np.array([theta, 0.0])
            mode = 1 if torque(t) > 0 else -1
        else:
            def stop(t, x):
                return x[1]
            stop.terminal, stop.direction = True, -mode
            sol = solve_ivp(slip_rhs(mode), (t, t_end), x, events=stop, dense_output=True,
                            rtol=1e-12, atol=1e-14, method='DOP853')
            t1 = sol.t_events[0][0] if sol.t_events[0].size else t_end
            segments.append((t, t1, mode, sol.sol))
            x = sol.sol(t1)
            x[1] = 0.0
            t = t1
            if abs(torque(t)) <= STATIC:
                mode = 0
            else:                                                # passes straight through omega = 0
                mode = 1 if torque(t) > 0 else -1
    return segments, sticks


def reference_at(segments, times):
    out = np.empty((len(times), 2))
    for k, tk in enumerate(times):
        for t0, t1, _, dense in segments:
            if t0 - 1e-12 <= tk <= t1 + 1e-12:
                out[k] = dense(tk)
                break
    return out


@pytest.fixture(scope='module')
def reference():
    segments, sticks = motor_reference()
    modes = {mode for *_, mode, _ in segments}
    assert modes == {-1, 0, 1} and len(sticks) >= 3, 'the test case must stick and slip both ways'
    return segments, sticks


def run_plant(dt, t_end=T_END):
    """Filippov fast path (MotorPlant with one substep per step), u sampled at step starts."""
    plant = MotorPlant(PARAMS, substep=dt)
    steps = int(round(t_end / dt))
    states = np.empty((steps + 1, 2))
    states[0] = plant.state
    for k in range(steps):
        states[k + 1] = plant.advance(torque(k * dt), dt)
    return dt * np.arange(steps + 1), states


def run_sign_euler(dt, t_end=T_END):
    """Naive explicit Euler with sign(): eq. (29) as it stands."""
    steps = int(round(t_end / dt))
    states = np.empty((steps + 1, 2))
    theta = omega = 0.0
    states[0] = theta, omega
    for k in range(steps):
        friction = (A0 + A1 * math.exp(-(omega / PARAMS.omega_s) ** 2)) * np.sign(omega) + A2 * omega
        theta, omega = theta + dt * omega, omega + dt * (torque(k * dt) - friction) / J
        states[k + 1] = theta, omega
    return dt * np.arange(steps + 1), states


def stick_interiors(sticks, times, margin=0.02):
    masks = []
    for t0, t1 in sticks:
        if t1 - t0 > 3 * margin:
            masks.append((times > t0 + margin) & (times < t1 - margin))
    return masks


def test_stick_slip_converges_to_event_driven_reference_with_order_one(reference):
    segments, _ = reference
    grid = np.arange(0.0, T_END + 1e-9, 0.01)
    truth = reference_at(segments, grid)
    errors = []
    for dt in (1e-3, 5e-4, 2.5e-4, 1.25e-4):
        times, states = run_plant(dt)
        idx = np.rint(grid / dt).astype(int)
        err = np.abs(states[idx] - truth).max(axis=0)           # (theta, omega)
        errors.append(err)
    errors = np.array(errors)
    orders = np.log2(errors[:-1] / errors[1:])
    # Explicit Euler: first order in both the angle and the velocity, through every stick/slip event.
    assert np.all(orders > 0.8) and np.all(orders < 1.3), f'orders {orders}, errors {errors}'
    assert errors[-1, 0] < 2e-3 and errors[-1, 1] < 2e-2


def test_general_filippov_integrator_matches_fast_path_on_stick_slip(reference):
    dt = 1e-3
    system = motor_filippov_system(PARAMS, dt)
    times, general = integrate_fixed_step(system, [0.0, 0.0], 0.0, dt, int(T_END / dt), u=torque)
    _, fast = run_plant(dt)
    np.testing.assert_allclose(general, fast, rtol=0, atol=1e-9)


def test_while_stuck_omega_stays_in_band_and_angle_does_not_drift(reference):
    _, sticks = reference
    dt = 5e-4
    times, states = run_plant(dt)
    eps = motor_eps_max(PARAMS, dt, torque_bound=0.8)
    masks = stick_interiors(sticks, times)
    assert masks
    for mask in masks:
        assert np.abs(states[mask, 1]).max() < eps
        assert np.ptp(states[mask, 0]) < 1e-12, 'angle drifts while stuck'


def test_naive_sign_euler_chatters_filippov_does_not(reference):
    _, sticks = reference
    dt = 1e-3
    times, euler = run_sign_euler(dt)
    _, filippov = run_plant(dt)
    masks = stick_interiors(sticks, times)
    euler_amp = max(np.abs(euler[m, 1]).max() for m in masks)
    filippov_amp = max(np.abs(filippov[m, 1]).max() for m in masks)
    eps = motor_eps_max(PARAMS, dt, torque_bound=0.8)
    # Euler bounces across omega = 0 with an amplitude of the order of eq. (6)'s eps_max and no more.
    assert 0.1 * eps < euler_amp <= eps
    assert filippov_amp * 100.0 <= euler_amp, (filippov_amp, euler_amp)
    # ... and the sign of omega keeps flipping for Euler while stuck (chattering), never for Filippov.
    flips = sum(np.count_nonzero(np.diff(np.sign(euler[m, 1])) != 0) for m in masks)
    assert flips > 100


def test_eps_max_of_general_system_equals_motor_closed_form():
    dt = 1e-3
    system = motor_filippov_system(PARAMS, dt)
    points = np.array([[0.0, 1.0, -3.0], [0.0, 0.0, 0.0]])
    for u in (0.0, 0.45, -0.8):
        got = system.eps_max(dt, points, u=u)
        assert got.shape == (1,)
        assert got[0] == pytest.approx(motor_eps_max(PARAMS, dt, u), rel=1e-12)


def test_motor_mu_is_the_stick_condition_with_the_sign_of_eq9():
    """mu = (u + a0 + a1) / (2 (a0 + a1)) at omega = 0 (eq. (11) with the minus sign restored)."""
    system = motor_filippov_system(PARAMS, 1e-3)
    X = np.zeros((2, 1))
    for u in (-0.7, -0.5, -0.2, 0.0, 0.3, 0.49, 0.51, 1.2):
        ev = system.evaluate(X, 0.0, u)
        mu = (u + STATIC) / (2 * STATIC)
        if abs(u) <= STATIC:
            assert ev.sliding[0, 0] and ev.mu[0, 0] == pytest.approx(mu, abs=1e-15)
            assert ev.field[1, 0] == pytest.approx(0.0, abs=1e-12)
        else:                                                    # breakaway in the direction of u
            assert not ev.sliding[0, 0] and ev.mu[0, 0] == (1.0 if u > 0 else 0.0)
            assert ev.field[1, 0] == pytest.approx((u - math.copysign(STATIC, u)) / J, rel=1e-12)


# ---------------------------------------------------------------------------------------------------
# Two coupled surfaces
# ---------------------------------------------------------------------------------------------------
C12, C21 = 0.3, -0.4
JUMPS = np.array([[-2.0, 2.0 * C21], [2.0 * C12, -2.0]])      # row i: Delta_i


def drive(t):
    return np.array([1.2 * math.sin(t), 1.1 * math.cos(1.3 * t)])


def planar_base(t):
    """Field where x1 < 0 and x2 < 0 for x1' = -sign(x1) + c12 sign(x2) + d1, x2' = -sign(x2) + c21 sign(x1) + d2."""
    return np.array([1.0 - C12, 1.0 - C21]) + drive(t)


def planar_system(dt):
    def f_orig(X, t, u):
        return np.repeat(planar_base(t)[:, None], X.shape[1], axis=1)

    def surface(i):
        def gradient(X):
            g = np.zeros_like(X)
            g[i] = 1.0
            return g
        return DiscontinuitySurface(sigma=lambda X: X[i].copy(), gradient=gradient,
                                    jump=lambda X, t, u: np.repeat(JUMPS[i][:, None], X.shape[1], axis=1),
                                    name=f'x{i + 1} = 0')
    return FilippovSystem(f_orig, [surface(0), surface(1)], dt)


def planar_mode_field(t, mode):
    """Filippov field of a mode (per surface -1/+1 side or 0 sliding): (velocity (2,), mu (2,))."""
    mu = np.array([(m + 1) / 2.0 for m in mode])
    sliding = [i for i, m in enumerate(mode) if m == 0]
    f_tilde = planar_base(t) + sum(JUMPS[i] * mu[i] for i in range(2) if mode[i] != 0)
    if sliding:
        A = np.array([[JUMPS[j][i] for j in sliding] for i in sliding])   # grad_i . Delta_j = Delta_j[i]
        mu[sliding] = np.linalg.solve(A, -f_tilde[sliding])
    velocity = planar_base(t) + JUMPS[0] * mu[0] + JUMPS[1] * mu[1]
    velocity[sliding] = 0.0
    return velocity, mu


def planar_next_mode(t, x, mode, delta=1e-7):
    """The consistent Filippov mode just after t for the surfaces at zero (checked at t + delta)."""
    zero = [i for i in range(2) if mode[i] == 0 or abs(x[i]) < 1e-10]
    best = None
    for choice in itertools.product((-1, 0, 1), repeat=len(zero)):
        trial = list(mode)
        for i, m in zip(zero, choice):
            trial[i] = m
        velocity, mu = planar_mode_field(t + delta, trial)
        ok = all((-1e-12 <= mu[i] <= 1 + 1e-12) if trial[i] == 0 else (trial[i] * velocity[i] > 0)
                 for i in zero)
        if ok and (best is None or trial.count(0) > best.count(0)):
            best = trial
    assert best is not None, f'no consistent Filippov mode at t={t}, x={x}'
    return tuple(best)


def planar_reference(x0, t_end):
    t, x = 0.0, np.array(x0, dtype=float)
    mode = tuple(int(np.sign(v)) for v in x)
    segments, visited = [], set()
    while t < t_end - 1e-12:
        visited.add(mode)
        events = []
        for i in range(2):
            if mode[i] == 0:                                     # mu_i leaves [0, 1]
                for bound in (0.0, 1.0):
                    ev = (lambda j, b, m: lambda tt, xx: planar_mode_field(tt, m)[1][j] - b)(i, bound, mode)
                    ev.terminal = True
                    events.append(ev)
            else:                                                # x_i reaches its surface
                ev = (lambda j: lambda tt, xx: xx[j])(i)
                ev.terminal, ev.direction = True, -mode[i]
                events.append(ev)
        sol = solve_ivp(lambda tt, xx, mode=mode: planar_mode_field(tt, mode)[0], (t, t_end), x, events=events,
                        dense_output=True, rtol=1e-12, atol=1e-14, max_step=0.05)
        hit = [te[0] for te in sol.t_events if te.size and te[0] > t + 1e-12]
        t1 = min(hit) if hit else t_end
        segments.append((t, t1, sol.sol))
        x = sol.sol(t1)
        for i in range(2):
            if mode[i] == 0 or abs(x[i]) < 1e-9:                 # on a surface: exactly on it
                x[i] = 0.0
        t = t1
        if t < t_end - 1e-12:
            mode = planar_next_mode(t, x, mode)
    return segments, visited


def test_two_surfaces_sliding_on_each_and_on_their_corner_match_event_driven_reference():
    x0, t_end = [1.0, -0.5], 5.0
    segments, visited = planar_reference(x0, t_end)
    assert (0, 0) in visited and any(m.count(0) == 1 for m in visited), visited
    grid = np.arange(0.0, t_end + 1e-9, 0.01)
    truth = np.array([next(d(tk) for t0, t1, d in segments if t0 - 1e-12 <= tk <= t1 + 1e-12) for tk in grid])
    rms, worst, steps = [], [], (4e-3, 2e-3, 1e-3)
    for dt in steps:
        system = planar_system(dt)
        times, states = integrate_fixed_step(system, x0, 0.0, dt, int(round(t_end / dt)))
        idx = np.rint(grid / dt).astype(int)
        error = states[idx] - truth
        rms.append(np.sqrt(np.mean(error ** 2)))
        worst.append(np.abs(error).max())
        if dt == 1e-3:
            both = [system.evaluate(states[k], times[k]).sliding[:, 0].all() for k in range(0, len(times), 20)]
            assert sum(both) > 10, 'the corner x1 = x2 = 0 must be a joint sliding mode'
            corner = (np.abs(truth) < 1e-12).all(axis=1)
            inner = corner & np.roll(corner, 5) & np.roll(corner, -5)
            assert inner.any()
            # While the reference sits on the corner the integrator stays on it to rounding.
            assert np.abs(states[idx][inner]).max() < 1e-12
    # First order: the arrival time at a surface is off by up to one step, so the worst error is a
    # noisy O(dt); the RMS over the run shows the order cleanly.
    order = np.polyfit(np.log(steps), np.log(rms), 1)[0]
    assert 0.8 < order < 1.6, (order, rms)
    assert np.all(np.array(worst) < 1.5 * np.array(steps)), worst


# ---------------------------------------------------------------------------------------------------
# A repelling surface: states in its band leave it with the one-sided field
# ---------------------------------------------------------------------------------------------------
def repelling_system(dt):
    """sigma = x0 with both one-sided fields pointing away from it.

    x0' = 0.8 + 0.3 cos t (x0 > 0) or -1 - 0.3 cos t (x0 < 0); x1' = 1 + 0.2 x0 on both sides.
    """
    def f_orig(X, t, u):                                         # x0 < 0 side
        return np.stack([np.full(X.shape[1], -1.0 - 0.3 * math.cos(t)), 1.0 + 0.2 * X[0]])

    def jump(X, t, u):
        return np.stack([np.full(X.shape[1], 1.8 + 0.6 * math.cos(t)), np.zeros(X.shape[1])])

    def gradient(X):
        g = np.zeros_like(X)
        g[0] = 1.0
        return g
    surface = DiscontinuitySurface(sigma=lambda X: X[0].copy(), gradient=gradient, jump=jump, name='x0 = 0')
    return FilippovSystem(f_orig, [surface], dt)


def repelling_reference(c, x1_0, t):
    """The closed-form solution that leaves x0 = 0 on the side of c (x0 = 0 exactly: the x0 < 0 side)."""
    if c > 0:
        x0 = c + 0.8 * t + 0.3 * np.sin(t)
        x1 = x1_0 + t + 0.2 * (c * t + 0.4 * t ** 2 + 0.3 * (1.0 - np.cos(t)))
    else:
        x0 = c - t - 0.3 * np.sin(t)
        x1 = x1_0 + t + 0.2 * (c * t - 0.5 * t ** 2 - 0.3 * (1.0 - np.cos(t)))
    return np.stack([x0, x1], axis=-1)


def test_states_in_the_band_of_a_repelling_surface_leave_it_and_converge_to_the_reference():
    t_end, errors, steps = 2.0, [], (4e-3, 2e-3, 1e-3)
    for dt in steps:
        system = repelling_system(dt)
        offsets = np.array([0.5, -0.5, 0.0]) * dt                # inside the eq. (6) band (~1.3 dt)
        x0 = np.stack([offsets, np.full(3, 0.25)])
        ev = system.evaluate(x0)
        assert ev.active.all() and not ev.sliding.any(), 'repelling: in the band, never sliding'
        times, states = integrate_fixed_step(system, x0, 0.0, dt, int(round(t_end / dt)))
        err = max(np.abs(states[:, :, j] - repelling_reference(c, 0.25, times)).max()
                  for j, c in enumerate(offsets))
        errors.append(err)
    errors = np.array(errors)
    orders = np.log2(errors[:-1] / errors[1:])
    # Held on the surface, the error would be O(1) (x0 should reach ~2.3 at t = 2) at every dt.
    assert np.all(errors < 2.0 * np.array(steps)), errors
    assert np.all(orders > 0.8) and np.all(orders < 1.3), (orders, errors)


def attracting_and_repelling_system(dt):
    """x0 = 0 attracts (A_00 = -2), x1 = 0 repels (A_11 = +2); the jumps are coupled."""
    jumps = np.array([[-2.0, 0.3], [0.4, 2.0]])                  # row i: Delta_i

    def f_orig(X, t, u):
        return np.stack([np.full(X.shape[1], 0.9), np.full(X.shape[1], -1.0 + 0.2 * math.cos(t))])

    def surface(i):
        def gradient(X):
            g = np.zeros_like(X)
            g[i] = 1.0
            return g
        return DiscontinuitySurface(sigma=lambda X: X[i].copy(), gradient=gradient,
                                    jump=lambda X, t, u: np.repeat(jumps[i][:, None], X.shape[1], axis=1))
    return FilippovSystem(f_orig, [surface(0), surface(1)], dt)


def test_corner_of_an_attracting_and_a_repelling_surface_slides_on_one_and_leaves_the_other():
    """Reference: x0 slides (mu_0 = (0.9 + 0.4 [x1 > 0]) / 2); x1 leaves on the side it starts on:
    x1' = 1.195 + 0.2 cos t above (mu_0 = 0.65), -0.865 + 0.2 cos t below (mu_0 = 0.45)."""
    t_end, errors, steps = 2.0, [], (4e-3, 2e-3, 1e-3)
    for dt in steps:
        system = attracting_and_repelling_system(dt)
        x0 = np.array([[0.3 * dt, -0.3 * dt], [0.4 * dt, -0.4 * dt]])
        ev = system.evaluate(x0)
        assert ev.active.all() and ev.sliding[0].all() and not ev.sliding[1].any()
        times, states = integrate_fixed_step(system, x0, 0.0, dt, int(round(t_end / dt)))
        up = 0.4 * dt + 1.195 * times + 0.2 * np.sin(times)
        down = -0.4 * dt - 0.865 * times + 0.2 * np.sin(times)
        err = max(np.abs(states[1:, 0, :]).max(), np.abs(states[:, 1, 0] - up).max(),
                  np.abs(states[:, 1, 1] - down).max())
        errors.append(err)
    assert np.all(np.array(errors) < 2.0 * np.array(steps)), errors


# ---------------------------------------------------------------------------------------------------
# Several surfaces with non-orthogonal gradients: the joint step back onto the intersection
# ---------------------------------------------------------------------------------------------------
ANGLE = math.radians(10.0)
G = np.array([[1.0, math.cos(ANGLE)], [0.0, math.sin(ANGLE)], [0.0, 0.0]])   # columns: the two gradients


def narrow_corner_system(dt, **options):
    """x in R^3, sigma_i = g_i . x with gradients 10 degrees apart, Delta_i = -2 g_i, f_orig = G (1, 1) + v e_2.

    eq. (11): mu = (1/2, 1/2) and the averaged field is v e_2 with v = 0.7 + 0.2 sin t: the state slides along
    the x2 axis (the intersection) with x2(t) = x2(0) + 0.7 t + 0.2 (1 - cos t).
    """
    def f_orig(X, t, u):
        f = np.repeat((G @ np.ones(2))[:, None], X.shape[1], axis=1)
        f[2] = 0.7 + 0.2 * math.sin(t)
        return f

    def surface(i):
        g = G[:, i]
        return DiscontinuitySurface(sigma=lambda X: g @ X, gradient=lambda X: np.repeat(g[:, None], X.shape[1], 1),
                                    jump=lambda X, t, u: np.repeat(-2.0 * g[:, None], X.shape[1], axis=1))
    return FilippovSystem(f_orig, [surface(0), surface(1)], dt, **options)


def narrow_corner_start(dt):
    sigma0 = np.array([0.3, -0.25]) * dt                         # inside both bands (~2 dt wide)
    return np.linalg.lstsq(G.T, sigma0, rcond=None)[0] + np.array([0.0, 0.0, 0.1])


def test_narrow_corner_is_reached_in_one_step_and_followed_along_the_intersection():
    dt, steps = 1e-3, 1000
    system = narrow_corner_system(dt)
    x0 = narrow_corner_start(dt)
    assert system.evaluate(x0).sliding.all()
    times, states = integrate_fixed_step(system, x0, 0.0, dt, steps)
    sigma = states @ G                                            # (steps + 1, 2)
    # Per-surface attraction terms would flip the sign of sigma every step and shrink it only x0.985.
    assert np.abs(sigma[1:]).max() < 1e-12 * np.abs(sigma[0]).max() / dt, sigma[:4]
    x2 = 0.1 + 0.7 * times + 0.2 * (1.0 - np.cos(times))
    assert np.abs(states[:, 2] - x2).max() < 2.0 * dt


def test_narrow_corner_with_half_gain_halves_both_sigmas_every_step_without_flipping():
    dt = 1e-3
    system = narrow_corner_system(dt, attraction_gain=0.5)
    _, states = integrate_fixed_step(system, narrow_corner_start(dt), 0.0, dt, 8)
    sigma = states @ G
    expected = sigma[0] * 0.5 ** np.arange(9)[:, None]
    np.testing.assert_allclose(sigma, expected, rtol=1e-9, atol=1e-15)


def test_curved_surfaces_at_a_narrow_angle_converge_quadratically_onto_their_intersection():
    """Two cylinders x0 - 0.5 x2^2 ... meeting at ~10 degrees; no tangential drive, so the intersection is
    reached to rounding within a few steps (the joint step is one Newton step for the pair)."""
    dt = 1e-3
    c = math.cos(ANGLE) / math.sin(ANGLE)

    def sigma1(X):
        return X[0] + 0.5 * X[0] ** 2 + 0.3 * X[1] ** 2

    def sigma2(X):
        return X[0] + X[1] / c + 0.4 * X[1] ** 2

    def grad1(X):
        return np.stack([1.0 + X[0], 0.6 * X[1], np.zeros(X.shape[1])])

    def grad2(X):
        return np.stack([np.ones(X.shape[1]), 1.0 / c + 0.8 * X[1], np.zeros(X.shape[1])])

    def f_orig(X, t, u):
        return grad1(X) + grad2(X)

    surfaces = [DiscontinuitySurface(sigma1, grad1, lambda X, t, u: -2.0 * grad1(X)),
                DiscontinuitySurface(sigma2, grad2, lambda X, t, u: -2.0 * grad2(X))]
    system = FilippovSystem(f_orig, surfaces, dt)
    x = np.array([0.4 * dt, -0.3 * dt, 0.0])
    assert system.evaluate(x).sliding.all()
    _, states = integrate_fixed_step(system, x, 0.0, dt, 6)
    sig = np.abs(np.stack([sigma1(states.T), sigma2(states.T)]))
    assert sig[:, 4:].max() < 1e-15, sig
