"""Property-based fuzzing of the Filippov field: generated systems, surfaces and states.

Every generated case gives either a finite field of the right shape, obeying the sliding rules, or one of
the documented one-line ValueErrors; no other exception and no floating-point warning escapes.
Generated: 1-4 states, 1-3 surfaces (planes with zero, parallel and nearly parallel gradients; spheres and
cones whose gradient vanishes at a point), constant, zero, tangential and state-dependent jumps, affine
time-dependent base fields, states on, near and far from the surfaces up to 1e300, local or fixed bands.

Seeded (derandomized) and bounded: a few seconds in CI. A bigger run:
``RUKF_FUZZ_FILIPPOV_EXAMPLES=20000 scripts/test.sh test/test_dynamics_filippov_fuzz.py``.
"""
import os
import re
import warnings

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from rukf_ros.dynamics import DiscontinuitySurface, FilippovSystem, integrate_fixed_step

EXAMPLES = int(os.environ.get('RUKF_FUZZ_FILIPPOV_EXAMPLES', '300'))
FUZZ = dict(derandomize=True, database=None, deadline=None,
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# The documented errors (module docstring of rukf_ros.dynamics.filippov and integrate_fixed_step).
DOCUMENTED = [re.compile(p) for p in (
    r'^state X is not finite \(NaN/Inf\) in column\(s\) \[',
    r'^(f_orig|(surface \d|s\d) (sigma|gradient|jump)) returned (NaN/Inf|shape)',
    r'^gradient of (surface \d|s\d) (vanishes|is too small or too large to project) .*at column\(s\) \[',
    r'^(eq\. \(11\) system|eq\. \(11\) right-hand side|attraction \(Gram\) system|averaged field|'
    r'discontinuous field) overflows ',
    r'^one Euler step of dt=\S+ from the projection onto (surface \d|s\d) overflows$',
    r'^eq\. \(11\) system is singular at column\(s\) \[',
    r'^field returned (NaN/Inf|shape)', r'^state overflowed at step \d+',
)]

# Structure (kinds, sizes, special magnitudes, where a state lies) is drawn by hypothesis; the O(1) numbers
# come from a numpy generator seeded by a drawn integer, so that they are spread out rather than the simple
# values hypothesis favours (0, 1), which would make nearly every jump zero and nothing slide.
SPECIAL = [0.0, 1e-300, 1e-8, 1e8, 1e150, 1e300]


def magnitude(draw):
    """1 most of the time, a special magnitude (zero, tiny, huge) now and then."""
    return draw(st.sampled_from(SPECIAL)) if draw(st.integers(0, 7)) == 7 else 1.0


def _dot(a, X):
    """a (r, n) or (n,) times X (n, m) column by column, in a fixed order (``@`` would round differently
    for one column and for several, and the module's bit-for-bit claim assumes column-wise callables)."""
    a2 = np.atleast_2d(a)
    acc = a2[:, :1] * X[0]
    for k in range(1, X.shape[0]):
        acc = acc + a2[:, k:k + 1] * X[k]
    return acc if np.ndim(a) == 2 else acc[0]


def _quiet(fn):
    """Generated callables overflow quietly: their Inf output is the documented error, not a warning."""
    def wrapped(*args):
        with np.errstate(all='ignore'):
            return fn(*args)
    return wrapped


def make_surface(draw, rng, n, index, base_velocity, planes):
    kind = draw(st.sampled_from(['plane', 'plane', 'near parallel', 'sphere', 'cone']))
    if kind == 'near parallel' and planes:
        g = planes[0] + draw(st.sampled_from([0.0, 1e-12, 1e-6, 0.2])) * rng.uniform(-1, 1, n)
        kind = 'plane'
    else:
        g = rng.uniform(-2, 2, n) * magnitude(draw)
    offset = rng.uniform(-1, 1) * draw(st.sampled_from([0.0, 1e-6, 1.0]))
    centre = rng.uniform(-1, 1, n) * magnitude(draw)
    weights = rng.uniform(-2, 2, n) * magnitude(draw)
    if kind == 'plane':
        planes.append(g)
        sigma = _quiet(lambda X: _dot(g, X) + offset)
        gradient = _quiet(lambda X: np.repeat(g[:, None], X.shape[1], axis=1))
        normal = g
    elif kind == 'sphere':                                       # sum w (x - c)^2 - offset: zero gradient at c
        sigma = _quiet(lambda X: _dot(weights, (X - centre[:, None]) ** 2) - offset)
        gradient = _quiet(lambda X: 2.0 * weights[:, None] * (X - centre[:, None]))
        normal = weights
    else:                                                        # x0^2 - x_last^2: apex on the surface
        sign = np.ones(n)
        sign[-1] = -1.0
        sigma = _quiet(lambda X: _dot(sign, (X - centre[:, None]) ** 2))
        gradient = _quiet(lambda X: 2.0 * sign[:, None] * (X - centre[:, None]))
        normal = sign
    jump_kind = draw(st.sampled_from(['attracting', 'attracting', 'attracting', 'repelling', 'repelling',
                                      'constant', 'zero', 'tangential', 'state-dependent']))
    d = rng.uniform(-2, 2, n) * magnitude(draw)
    with np.errstate(all='ignore'):
        size = np.linalg.norm(normal)
        if jump_kind == 'zero':
            d = np.zeros(n)
        elif jump_kind == 'tangential' and size > 0:
            d = d - normal * (normal @ d) / size ** 2
        elif jump_kind in ('attracting', 'repelling') and size > 0:
            # |grad . Delta| around the base field's normal velocity, so that mu often lands in [0, 1].
            strength = rng.uniform(1.0, 4.0) * max(1.0, base_velocity / size)
            d = (-strength if jump_kind == 'attracting' else strength) * normal + 0.1 * d
    if not np.all(np.isfinite(d)):
        d = np.zeros(n)
    if jump_kind == 'state-dependent':
        D = rng.uniform(-1, 1, (n, n))
        jump = _quiet(lambda X, t, u: _dot(D, X) + d[:, None])
    else:
        jump = _quiet(lambda X, t, u: np.repeat(d[:, None], X.shape[1], axis=1))
    name = draw(st.sampled_from(['', f's{index}']))
    return DiscontinuitySurface(sigma, gradient, jump, name=name)


@st.composite
def cases(draw):
    """(FilippovSystem, X (n, m), t)."""
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    n = draw(st.sampled_from([2, 3, 4, 1]))                      # (hypothesis favours the first choices)
    N = draw(st.sampled_from([1, 2, 3]))
    m = draw(st.sampled_from([3, 1, 5, 2]))
    K = rng.uniform(-0.5, 0.5, (n, n)) * magnitude(draw)
    k = rng.uniform(-2, 2, n) * magnitude(draw)
    w = rng.uniform(-1, 1, n) * magnitude(draw)
    f_orig = _quiet(lambda X, t, u: _dot(K, X) + (k + w * np.sin(t))[:, None])
    planes = []
    with np.errstate(all='ignore'):                              # about |f_orig| near the origin
        speed = np.linalg.norm(k) + np.linalg.norm(w) + 2.0 * np.linalg.norm(K)
    surface_list = [make_surface(draw, rng, n, i, speed, planes) for i in range(N)]
    dt = draw(st.sampled_from([1e-3, 1e-3, 1e-6, 0.1, 1.0]))
    eps = None if draw(st.integers(0, 3)) < 3 else [draw(st.sampled_from([1e-3, 0.0, 1e-9, 1.0])) for _ in range(N)]
    gain = draw(st.sampled_from([1.0, 1.0, 0.5, 1e-3]))
    on_singular = draw(st.sampled_from(['fallback', 'fallback', 'raise']))
    system = FilippovSystem(f_orig, surface_list, dt, eps=eps, attraction_gain=gain, on_singular=on_singular)
    columns = []
    for _ in range(m):
        x = rng.uniform(-2, 2, n) * magnitude(draw)
        where = draw(st.sampled_from(['on surfaces', 'on surfaces', 'on surfaces', 'as drawn', 'zero']))
        if where == 'zero':
            x = np.zeros(n)
        elif where == 'on surfaces':                             # Newton steps onto random surfaces, then a nudge
            first = int(rng.integers(N))
            for step in range(draw(st.sampled_from([3 * N, 1]))):  # in turn: toward their intersection
                s = surface_list[(first + step) % N]
                with np.errstate(all='ignore'):
                    g = s.gradient(x[:, None])[:, 0]
                    step = x - g * s.sigma(x[:, None])[0] / (g @ g)
                if np.all(np.isfinite(step)):
                    x = step
            x = x + draw(st.sampled_from([0.0, 0.0, 1e-12, 1e-6, 1e-4, 0.1])) * rng.uniform(-1, 1, n)
        columns.append(x)
    X = np.column_stack(columns)
    if draw(st.integers(0, 15)) == 15:                           # now and then a non-finite entry
        X[draw(st.integers(0, n - 1)), draw(st.integers(0, m - 1))] = draw(st.sampled_from([np.nan, np.inf]))
    t = draw(st.sampled_from([0.0, 0.3, 1e6]))
    return system, X, t


def _documented(error):
    message = str(error)
    return type(error) is ValueError and '\n' not in message and any(p.search(message) for p in DOCUMENTED)


def _evaluate(system, X, t):
    with warnings.catch_warnings():
        warnings.simplefilter('error', RuntimeWarning)           # unguarded overflow inside the module fails
        try:
            return system.evaluate(X, t, 0.2)
        except ValueError as error:
            assert _documented(error), repr(error)
            event('error: ' + re.sub(r'\d[\d.e+-]*|\[.*', '#', str(error))[:70])
            return None


@settings(max_examples=EXAMPLES, **FUZZ)
@given(cases())
def test_fuzzed_field_is_finite_and_obeys_the_sliding_rules_or_raises_a_documented_error(case):
    system, X, t = case
    ev = _evaluate(system, X, t)
    if ev is None:
        return
    n, m = X.shape
    N = system.num_surfaces
    assert ev.field.shape == (n, m) and np.all(np.isfinite(ev.field))
    event('field: ' + ('some sliding' if ev.sliding.any() else 'in a band, none sliding' if ev.active.any()
                       else 'on no band') + (', some singular' if ev.singular.any() else ''))
    for name in ('mu', 'eps', 'active', 'sliding'):
        assert getattr(ev, name).shape == (N, m), name
    assert np.all(np.isfinite(ev.mu)) and np.all(ev.eps >= 0.0)
    # Filippov's condition: a surface holds the state only inside its band, with mu in [0, 1] and attraction.
    assert not np.any(ev.sliding & ~ev.active)
    assert np.all((ev.mu[ev.sliding] >= 0.0) & (ev.mu[ev.sliding] <= 1.0))
    grads = np.stack([s.gradient(X) for s in system.surfaces])
    jumps = np.stack([s.jump(X, t, 0.2) for s in system.surfaces])
    with np.errstate(all='ignore'):
        own = np.einsum('inm,inm->im', grads, jumps)              # grad_i . Delta_i
    assert np.all(own[ev.sliding] < 0.0), 'a surface that is not attracting holds the state'
    assert np.all(np.isin(ev.mu[~ev.sliding], (0.0, 0.5, 1.0)))   # off the sliding set: one-sided fields
    # A column on no band gets exactly the discontinuous field of eq. (7)-(8).
    free = ~ev.active.any(axis=0)
    if free.any():
        np.testing.assert_array_equal(ev.field[:, free], system.discontinuous_field(X, t, 0.2)[:, free])
    # Vectorised equals column by column, bit for bit.
    for j in range(m):
        single = _evaluate(system, X[:, j], t)
        assert single is not None, f'column {j} alone raised, the whole batch did not'
        np.testing.assert_array_equal(single.field, ev.field[:, j])


@settings(max_examples=max(1, EXAMPLES // 2), **FUZZ)
@given(cases(), st.integers(1, 5))
def test_fuzzed_integration_stays_finite_or_raises_a_documented_error(case, steps):
    system, X, t = case
    with warnings.catch_warnings():
        warnings.simplefilter('error', RuntimeWarning)
        try:
            _, states = integrate_fixed_step(system, X, t, system.dt, steps, u=0.2)
        except ValueError as error:
            assert _documented(error) or str(error).startswith('x0 is not finite'), repr(error)
            return
    assert states.shape == (steps + 1,) + X.shape and np.all(np.isfinite(states))
