"""FilippovSystem.field: vectorisation, the eq. (11)-(13) rules on a known case, and bad input."""
import numpy as np
import pytest

from rukf_ros.dynamics import DiscontinuitySurface, FilippovSystem, motor_filippov_system


def linear_surface(i, jump_column, name=None):
    jump_column = np.asarray(jump_column, dtype=float)

    def gradient(X):
        g = np.zeros_like(X)
        g[i] = 1.0
        return g
    return DiscontinuitySurface(sigma=lambda X: X[i].copy(), gradient=gradient,
                                jump=lambda X, t, u: np.repeat(jump_column[:, None], X.shape[1], axis=1),
                                name=name or f'x{i}')


def coupled_planar(dt=1e-3, **options):
    """Two coupled surfaces (x0 = 0, x1 = 0) with a time- and state-dependent base field."""
    def f_orig(X, t, u):
        return np.stack([0.7 + 1.2 * np.sin(t) + 0.1 * X[1], 1.4 + 1.1 * np.cos(1.3 * t) - 0.05 * X[0]])
    return FilippovSystem(f_orig, [linear_surface(0, [-2.0, -0.8]), linear_surface(1, [0.6, -2.0])], dt,
                          **options)


def mixed_columns(rng, m, band):
    """Columns on, near and far from both surfaces and their corner."""
    X = rng.normal(0.0, 1.0, (2, m))
    X[:, : m // 3] *= band                                       # inside the bands
    X[0, m // 3: m // 2] = 0.0                                   # exactly on x0 = 0
    X[1, m // 2: 2 * m // 3] *= band
    return X


@pytest.mark.parametrize('make', [coupled_planar, lambda: motor_filippov_system(dt=1e-3)])
def test_vectorised_field_equals_column_by_column_bit_for_bit(make):
    system = make()
    rng = np.random.default_rng(7)
    X = mixed_columns(rng, 60, band=1e-3)
    slid = 0
    for t, u in ((0.3, 0.2), (2.0, -0.7), (4.1, 0.45)):
        ev = system.evaluate(X, t, u)
        assert ev.active.any() and (~ev.active).any()
        slid += ev.sliding.sum()
        columns = np.column_stack([system.field(X[:, j], t, u) for j in range(X.shape[1])])
        assert np.array_equal(ev.field, columns)
    assert slid > 0


def test_corner_mu_solves_the_joint_system_and_keeps_the_state_on_both_surfaces():
    system = coupled_planar()
    X = np.zeros((2, 1))
    t = 0.0
    ev = system.evaluate(X, t)
    base = np.array([0.7, 1.4 + 1.1])
    A = np.array([[-2.0, 0.6], [-0.8, -2.0]])                   # A_ij = grad_i . Delta_j
    mu = np.linalg.solve(A, -base)                                # eq. (11) with the minus of eq. (9)
    assert np.all((mu > 0) & (mu < 1))
    np.testing.assert_allclose(ev.mu[:, 0], mu, rtol=1e-13)
    assert ev.sliding.all()
    np.testing.assert_allclose(ev.field[:, 0], 0.0, atol=1e-14)


def test_surface_with_mu_outside_range_is_crossed_and_the_other_is_solved_again():
    """At the corner x1 slides but x0 is crossed: mu_0 takes the sign rule, mu_1 is re-solved."""
    def f_orig(X, t, u):
        return np.stack([np.full(X.shape[1], 3.0), np.full(X.shape[1], 0.5)])
    system = FilippovSystem(f_orig, [linear_surface(0, [-1.0, 0.4]), linear_surface(1, [0.3, -2.0])], 1e-3)
    ev = system.evaluate(np.zeros((2, 1)))
    assert ev.active.all()
    assert ev.mu[0, 0] == 1.0 and not ev.sliding[0, 0]          # 3 - 1 > 0 on both sides: crossed upwards
    f_tilde = np.array([3.0, 0.5]) + np.array([-1.0, 0.4])      # x0 > 0 side
    assert ev.sliding[1, 0] and ev.mu[1, 0] == pytest.approx(f_tilde[1] / 2.0, rel=1e-14)
    assert ev.field[1, 0] == pytest.approx(0.0, abs=1e-14)
    assert ev.field[0, 0] == pytest.approx(3.0 - 1.0 + 0.3 * ev.mu[1, 0], rel=1e-14)


def test_attraction_returns_a_linear_surface_in_one_euler_step():
    system = motor_filippov_system(dt=1e-3)
    X = np.array([[0.0], [1e-4]])                               # inside the band, stuck torque
    ev = system.evaluate(X, 0.0, 0.2)
    assert ev.sliding[0, 0]
    assert (X + 1e-3 * ev.field)[1, 0] == pytest.approx(0.0, abs=1e-18)
    half = motor_filippov_system(dt=1e-3, attraction_gain=0.5)
    assert (X + 1e-3 * half.field(X, 0.0, 0.2))[1, 0] == pytest.approx(0.5e-4, rel=1e-12)


def test_fixed_band_overrides_eq6():
    system = motor_filippov_system(dt=1e-3, eps=[1e-6])
    ev = system.evaluate(np.array([[0.0, 0.0], [5e-7, 5e-6]]), 0.0, 0.1)
    assert ev.active[0].tolist() == [True, False]
    np.testing.assert_array_equal(ev.eps, 1e-6)


# -- bad input ----------------------------------------------------------------------------------------
@pytest.mark.parametrize('bad', [np.nan, np.inf, -np.inf])
def test_non_finite_state_is_rejected(bad):
    system = coupled_planar()
    X = np.zeros((2, 3))
    X[1, 2] = bad
    with pytest.raises(ValueError, match=r'not finite.*column\(s\) \[2\]'):
        system.field(X)


def test_gradient_of_wrong_shape_is_rejected():
    bad = DiscontinuitySurface(sigma=lambda X: X[0].copy(), gradient=lambda X: np.ones(X.shape[1]),
                               jump=lambda X, t, u: np.zeros_like(X), name='flat')
    system = FilippovSystem(lambda X, t, u: np.zeros_like(X), [bad], 1e-3)
    with pytest.raises(ValueError, match='flat gradient returned shape'):
        system.field(np.zeros((2, 4)))


def test_non_finite_callable_output_and_vanishing_gradient_are_rejected():
    nan_field = FilippovSystem(lambda X, t, u: np.full_like(X, np.nan), [linear_surface(0, [1.0, 0.0])], 1e-3)
    with pytest.raises(ValueError, match='f_orig returned NaN'):
        nan_field.field(np.zeros((2, 1)))
    flat = DiscontinuitySurface(sigma=lambda X: X[0] * 0.0, gradient=lambda X: np.zeros_like(X),
                                jump=lambda X, t, u: np.ones_like(X))
    system = FilippovSystem(lambda X, t, u: np.zeros_like(X), [flat], 1e-3)
    with pytest.raises(ValueError, match='gradient of surface 0 vanishes'):
        system.field(np.zeros((2, 1)))


def test_singular_eq11_falls_back_to_sign_rule_or_raises():
    """A jump tangential to its surface (grad . Delta = 0): no sliding mode exists."""
    def f_orig(X, t, u):
        return np.stack([np.full(X.shape[1], 0.5), np.zeros(X.shape[1])])
    tangential = linear_surface(0, [0.0, 1.0])
    system = FilippovSystem(f_orig, [tangential], 1e-3)
    X = np.array([[0.0, 1e-5, -1e-5], [0.0, 0.0, 0.0]])
    ev = system.evaluate(X)
    assert ev.active.all() and ev.singular.all() and not ev.sliding.any()
    np.testing.assert_array_equal(ev.mu[0], [0.5, 1.0, 0.0])    # eq. (8) sign rule
    assert np.all(np.isfinite(ev.field))
    np.testing.assert_array_equal(ev.field[1], [0.5, 1.0, 0.0])
    strict = FilippovSystem(f_orig, [tangential], 1e-3, on_singular='raise')
    with pytest.raises(ValueError, match=r'singular at column\(s\) \[0, 1, 2\]'):
        strict.field(X)


def test_zero_jump_is_singular_and_gives_the_continuous_field():
    def f_orig(X, t, u):
        return np.stack([np.full(X.shape[1], -0.3), np.ones(X.shape[1])])
    system = FilippovSystem(f_orig, [linear_surface(0, [0.0, 0.0])], 1e-3)
    ev = system.evaluate(np.zeros((2, 1)))
    np.testing.assert_array_equal(ev.field[:, 0], [-0.3, 1.0])
    assert ev.singular[0]


@pytest.mark.parametrize('kwargs, match', [
    (dict(dt=0.0), 'dt must be'), (dict(dt=np.nan), 'dt must be'),
    (dict(eps=[1e-3, 1e-3]), 'eps must be 1'), (dict(eps=[-1.0]), 'eps must be 1'),
    (dict(attraction_gain=1.5), 'attraction_gain'), (dict(on_singular='ignore'), 'on_singular'),
])
def test_bad_construction_arguments(kwargs, match):
    args = dict(dt=1e-3)
    args.update(kwargs)
    dt = args.pop('dt')
    with pytest.raises(ValueError, match=match):
        FilippovSystem(lambda X, t, u: X, [linear_surface(0, [1.0])], dt, **args)
    with pytest.raises(ValueError, match='at least one'):
        FilippovSystem(lambda X, t, u: X, [], 1e-3)


def test_integrator_rejects_a_step_other_than_the_systems():
    from rukf_ros.dynamics import integrate_fixed_step
    system = motor_filippov_system(dt=1e-3)
    with pytest.raises(ValueError, match='differs from the step'):
        integrate_fixed_step(system, [0.0, 0.0], 0.0, 2e-3, 10, u=0.1)
    with pytest.raises(ValueError, match='x0 is not finite'):
        integrate_fixed_step(system, [0.0, np.nan], 0.0, 1e-3, 10, u=0.1)


# -- vanishing gradients: an error only where the gradient is needed -----------------------------------
def circle(radius2, jump=(-1.0, 0.0)):
    """sigma = x0^2 + x1^2 - radius2: the gradient 2x vanishes at the centre."""
    jump = np.asarray(jump, dtype=float)
    return DiscontinuitySurface(sigma=lambda X: X[0] ** 2 + X[1] ** 2 - radius2, gradient=lambda X: 2.0 * X,
                                jump=lambda X, t, u: np.repeat(jump[:, None], X.shape[1], axis=1), name='circle')


def constant_field(X, t, u):
    return np.stack([np.full(X.shape[1], 0.5), np.full(X.shape[1], 0.2)])


def test_centre_of_a_circle_far_from_it_takes_the_sign_rule():
    system = FilippovSystem(constant_field, [circle(1.0)], 1e-3)
    X = np.array([[0.0, 1.0, 3.0], [0.0, 0.0, 0.0]])            # centre (sigma = -1), on it, outside
    ev = system.evaluate(X)
    assert not ev.active[0, 0] and ev.mu[0, 0] == 0.0
    np.testing.assert_array_equal(ev.field[:, 0], [0.5, 0.2])    # f_orig: the inside
    np.testing.assert_array_equal(ev.field[:, 2], [-0.5, 0.2])   # f_orig + jump: the outside
    assert ev.active[0, 1]
    # The centre alone, and with a fixed band narrower than its distance: the same.
    np.testing.assert_array_equal(system.field(X[:, :1])[:, 0], [0.5, 0.2])
    fixed = FilippovSystem(constant_field, [circle(1.0)], 1e-3, eps=[1e-3])
    np.testing.assert_array_equal(fixed.field(X[:, :1])[:, 0], [0.5, 0.2])


def test_vanishing_gradient_inside_the_band_raises_with_local_and_with_fixed_eps():
    tiny = circle(1e-9)                                           # the centre lies inside the band
    fixed = FilippovSystem(constant_field, [tiny], 1e-3, eps=[1e-6])
    with pytest.raises(ValueError, match=r'gradient of circle vanishes at column\(s\) \[1\]'):
        fixed.field(np.array([[1.0, 0.0], [0.0, 0.0]]))
    local = FilippovSystem(constant_field, [tiny], 1e-3)
    with pytest.raises(ValueError, match=r'gradient of circle vanishes at column\(s\) \[0\]'):
        local.field(np.zeros((2, 1)))
    cone = DiscontinuitySurface(sigma=lambda X: X[0] ** 2 - X[1] ** 2, gradient=lambda X: 2.0 * X * [[1.0], [-1.0]],
                                jump=lambda X, t, u: -np.ones_like(X))
    with pytest.raises(ValueError, match=r'gradient of surface 0 vanishes at column\(s\) \[0\]'):
        FilippovSystem(constant_field, [cone], 1e-3).field(np.zeros((2, 1)))   # its apex: on the surface


def test_labels_name_the_surface_in_every_message():
    def jump_nan_on_x0_surface(X, t, u):                          # finite at the states, NaN at their projection
        return np.where(X[0] == 0.0, np.nan, 1.0) * np.ones_like(X)
    surfaces = [linear_surface(0, [-1.0, 0.0], name=''), linear_surface(1, [0.0, -1.0], name='')]
    surfaces[1] = DiscontinuitySurface(surfaces[1].sigma, surfaces[1].gradient, jump_nan_on_x0_surface)
    system = FilippovSystem(constant_field, surfaces, 1e-3)
    with pytest.raises(ValueError, match=r'^surface 1 jump returned NaN/Inf'):
        system.field(np.array([[1e-5], [0.3]]))

    def sigma_nan_far_up(X):
        return np.where(X[1] > 10.0, np.nan, X[0])
    s = linear_surface(0, [-1.0, 0.0], name='')
    far = FilippovSystem(lambda X, t, u: np.stack([np.zeros(X.shape[1]), np.full(X.shape[1], 100.0)]),
                         [DiscontinuitySurface(sigma_nan_far_up, s.gradient, s.jump)], 1e-3)
    with pytest.raises(ValueError, match=r'^surface 0 sigma returned NaN/Inf'):
        far.field(np.array([[0.0], [9.99]]))


def test_integrator_rejects_non_finite_x0_naming_it_not_its_shape():
    from rukf_ros.dynamics import integrate_fixed_step
    system = motor_filippov_system(dt=1e-3)
    with pytest.raises(ValueError, match=r'x0 is not finite') as info:
        integrate_fixed_step(system, [0.0, np.nan], 0.0, 1e-3, 10, u=0.1)
    assert 'shape' not in str(info.value)
    with pytest.raises(ValueError, match=r'x0 must have shape'):
        integrate_fixed_step(system, np.zeros((2, 2, 2)), 0.0, 1e-3, 10, u=0.1)


def test_integrator_with_a_plain_callable_stops_at_a_non_finite_field():
    from rukf_ros.dynamics import integrate_fixed_step

    def blows_up(X, t, u):
        return np.where(t >= 0.0045, np.nan, 1.0) * np.ones_like(X)
    with pytest.raises(ValueError, match=r'field returned NaN/Inf at step 5 \(t=0\.005\)'):
        integrate_fixed_step(blows_up, [0.0, 0.0], 0.0, 1e-3, 10)
    with pytest.raises(ValueError, match=r'field returned shape \(3,\) at step 0'):
        integrate_fixed_step(lambda X, t, u: np.zeros(3), [0.0, 0.0], 0.0, 1e-3, 10)
    with pytest.raises(ValueError, match=r'state overflowed at step 0'):
        integrate_fixed_step(lambda X, t, u: np.full_like(X, 1e308), [1e308, 0.0], 0.0, 1.0, 3)


def test_surface_with_a_tangential_jump_is_not_held_by_the_coupling_to_another():
    """x0 = 0 has a jump tangential to it (A_00 = 0) but coupled into x1 = 0 (A_10 = 1): the joint 2x2
    system is regular and would 'slide' on both with mu = (0.3, 0.4). Sliding on x1 alone, x0 = 0 repels
    (x0' = -0.2 + 0.5 mu_1 is 0.175 above, -0.075 below): x0 keeps the sign rule, x1 slides."""
    def f_orig(X, t, u):
        return np.stack([np.full(X.shape[1], -0.2), np.full(X.shape[1], 0.5)])
    surfaces = [linear_surface(0, [0.0, 1.0]), linear_surface(1, [0.5, -2.0])]
    system = FilippovSystem(f_orig, surfaces, 1e-3)
    X = np.array([[1e-5, -1e-5], [0.0, 0.0]])
    ev = system.evaluate(X)
    assert ev.active.all() and ev.singular.all()
    assert not ev.sliding[0].any() and ev.sliding[1].all()
    np.testing.assert_allclose(ev.mu, [[1.0, 0.0], [0.75, 0.25]], rtol=1e-15)
    np.testing.assert_allclose(ev.field[0], [0.175, -0.075], rtol=1e-14)
    with pytest.raises(ValueError, match=r'singular at column\(s\) \[0, 1\]'):
        FilippovSystem(f_orig, surfaces, 1e-3, on_singular='raise').field(X)


def test_huge_column_off_the_bands_beside_a_sliding_one_raises_no_floating_point_warning():
    """|Delta|^2 overflows at the far column (1e300): it is off every band, so it is not needed there."""
    import warnings

    def surface(i):
        s = linear_surface(i, [0.0, 0.0])
        e = np.eye(2)[:, i:i + 1]
        return DiscontinuitySurface(s.sigma, s.gradient, lambda X, t, u: -2.0 * e + 1e-3 * X)
    system = FilippovSystem(lambda X, t, u: np.full_like(X, 0.5), [surface(0), surface(1)], 1e-3)
    X = np.array([[1e-5, 1e300], [-1e-5, 1e300]])
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        ev = system.evaluate(X)
    assert ev.sliding[:, 0].all() and not ev.active[:, 1].any()
    np.testing.assert_allclose(ev.field[:, 1], 0.5 - 2.0 + 2e-3 * 1e300, rtol=1e-12)   # both mu = 1
