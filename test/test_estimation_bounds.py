"""Bounds in the filters (``bounds=``): without them nothing changes; with them the published estimate never
leaves them, the UKF's model never sees a sigma point outside them, the window filters' estimate is the
bound-constrained most probable point of the joint window posterior, and on a start-up from a wrong prior
the friction estimator's constrained estimate is closer to the truth."""
import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.estimation import IteratedWindowUKF, RecedingHorizonUKF, UnscentedKalmanFilter
from rukf_ros.estimation.constraints import Bounds, project_mean
from rukf_ros.estimation.linalg import block_view
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig

DT = 0.1
# x = [position, velocity, c]: a cart with an unknown viscous coefficient c >= 0 (the truth is 0, so an
# unconstrained estimate of c goes negative about half the time) and a tanh dry friction.
BOUNDS = Bounds.on(3, lower={2: 0.0})
FILTERS = {
    'ukf': lambda **kw: UnscentedKalmanFilter(**kw),
    'rukf': lambda **kw: RecedingHorizonUKF(horizon=4, **kw),
    'irukf': lambda **kw: IteratedWindowUKF(horizon=4, iterations=2, **kw),
    'irukf M=1': lambda **kw: IteratedWindowUKF(horizon=3, iterations=1, **kw),
}


def cart_fx(X, u):
    position, velocity, c = X
    return np.vstack([position + DT * velocity,
                      velocity + DT * (u - c * velocity - 0.5 * np.tanh(velocity / 0.2)), c])


def cart_hx(X):
    return X[:1] + 0.1 * np.sin(X[:1])


def cart_data(steps, seed, c=0.0):
    rng = np.random.default_rng(seed)
    us = [float(v) for v in 2.0 * np.sin(0.4 * np.arange(steps)) + 0.3 * rng.standard_normal(steps)]
    x = np.array([0.0, 0.0, c])
    ys = []
    for u in us:
        x = cart_fx(x[:, None], u)[:, 0] + np.array([1e-3, 1e-2, 0.0]) * rng.standard_normal(3)
        ys.append(cart_hx(x[:, None])[:, 0] + 0.05 * rng.standard_normal(1))
    return us, np.array(ys)


def common(measurement='hx', fx=cart_fx):
    kw = dict(fx=fx, Q=np.diag([1e-6, 1e-4, 1e-3]), R=np.array([[0.05 ** 2]]), x0=np.array([0.0, 0.0, 0.3]),
              P0=np.diag([0.01, 0.1, 0.5]))
    if measurement == 'hx':
        kw['hx'] = cart_hx
    else:
        kw['measurement_matrix'] = np.array([[1.0, 0.0, 0.0]])
    return kw


def unconstrained_twin(filt):
    """A deep copy of a window filter with its bounds off. (A deep copy does not keep the filters' work-array
    views tied to their arrays, so they are rebuilt here: the RUKF's head blocks, the IRUKF's chain buffers.)"""
    twin = copy.deepcopy(filt)
    twin.bounds = None
    if isinstance(twin, RecedingHorizonUKF):
        twin._head_blocks = [(blocks, block_view(blocks, chains, twin.n))
                             for chains, (blocks, _) in enumerate(twin._head_blocks, 1)]
    else:
        twin._buffers = {}
    return twin


def _state(filt):
    window = filt.window() if hasattr(filt, 'window') else None
    return filt.mean, filt.cov, window


# ---- without bounds nothing changes -----------------------------------------------------------------------
@pytest.mark.parametrize('name', FILTERS)
@pytest.mark.parametrize('measurement', ['hx', 'matrix'])
def test_bounds_none_is_bit_identical_and_inactive_bounds_change_nothing(name, measurement):
    us, ys = cart_data(60, seed=3)
    plain = FILTERS[name](**common(measurement))
    none = FILTERS[name](bounds=None, **common(measurement))
    # Bounds no estimate reaches: the bound handling runs on every step and must not change the estimate.
    inactive = FILTERS[name](bounds=Bounds.on(3, lower={2: -1e6}, upper={0: 1e6}), **common(measurement))
    for k, (y, u) in enumerate(zip(ys, us)):
        a, b, c = plain.step(y, u), none.step(y, u), inactive.step(y, u)
        np.testing.assert_array_equal(a.mean, b.mean, err_msg=f'k={k}')
        np.testing.assert_array_equal(a.cov, b.cov, err_msg=f'k={k}')
        assert plain.last_nis == none.last_nis
        np.testing.assert_allclose(c.mean, a.mean, rtol=0, atol=1e-12, err_msg=f'k={k}')
        np.testing.assert_allclose(c.cov, a.cov, rtol=0, atol=1e-12, err_msg=f'k={k}')
        if name != 'ukf':
            np.testing.assert_array_equal(plain.window().means, none.window().means)
            np.testing.assert_array_equal(plain.window().cov, none.window().cov)
            np.testing.assert_allclose(inactive.window().means, plain.window().means, rtol=0, atol=1e-12)


def test_unconstrained_cart_estimate_goes_negative():
    """The test model does what it is for: without bounds the estimate of c is negative on many steps."""
    us, ys = cart_data(200, seed=0)
    for name, make in FILTERS.items():
        filt = make(**common())
        c = np.array([filt.step(y, u).mean[2] for y, u in zip(ys, us)])
        assert (c < 0).mean() > 0.2, name


@pytest.mark.parametrize('name', FILTERS)
def test_bad_bounds_are_refused(name):
    with pytest.raises(ValueError, match='state dimension n = 3'):
        FILTERS[name](bounds=Bounds.on(5, lower={2: 0.0}), **common())
    with pytest.raises(ValueError, match='bounds must be a Bounds'):
        FILTERS[name](bounds=(0.0, 1.0), **common())


@pytest.mark.parametrize('name', FILTERS)
def test_bad_input_leaves_a_bounded_filter_unchanged(name):
    us, ys = cart_data(30, seed=1)
    filt = FILTERS[name](bounds=BOUNDS, **common())
    for y, u in zip(ys[:-1], us[:-1]):
        filt.step(y, u)
    before = copy.deepcopy(_state(filt))
    with pytest.raises(ValueError, match='y contains NaN'):
        filt.step(np.array([np.nan]), us[-1])
    after = _state(filt)
    np.testing.assert_array_equal(after[0], before[0])
    np.testing.assert_array_equal(after[1], before[1])
    if before[2] is not None:
        np.testing.assert_array_equal(after[2].means, before[2].means)


# ---- with bounds the published estimate stays inside, fuzzed ---------------------------------------------
class RecordingFx:
    """cart_fx that records the smallest c it was evaluated at."""

    def __init__(self):
        self.smallest_c = np.inf

    def __call__(self, X, u):
        self.smallest_c = min(self.smallest_c, float(X[2].min()))
        return cart_fx(X, u)


_value = st.floats(-3.0, 3.0, allow_nan=False)


# Abusive inputs mixed into the fuzzed stream: each is refused (ValueError, state unchanged) or, for a valid
# per-step Q, taken -- and the published estimate keeps its invariants either way.
_INDEFINITE_Q = np.array([[1e-6, 1e-2, 0.0], [1e-2, 1e-4, 0.0], [0.0, 0.0, 1e-3]])
_ABUSE = {'huge_y': dict(y=1e200), 'huge_negative_y': dict(y=-1e40), 'indefinite_Q': dict(Q=_INDEFINITE_Q),
          'psd_Q': dict(Q=np.diag([0.0, 1e-3, 1e-2]))}


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(FILTERS)), measurement=st.sampled_from(['hx', 'matrix']),
       stream=st.lists(st.tuples(_value, _value), min_size=20, max_size=40),
       prior_c=st.floats(-2.0, 2.0), truth_offset=st.floats(-1.0, 1.0),
       abuse=st.dictionaries(st.integers(0, 39), st.sampled_from(sorted(_ABUSE)), max_size=6))
def test_published_estimate_never_violates_the_bounds(name, measurement, stream, prior_c, truth_offset, abuse):
    fx = RecordingFx()
    kw = common(measurement, fx=fx)
    kw['x0'] = np.array([0.0, 0.0, prior_c])          # the prior may start outside the bounds
    filt = FILTERS[name](bounds=BOUNDS, **kw)
    for k, (y, u) in enumerate(stream):
        bad = _ABUSE.get(abuse.get(k), {})
        if 'y' in bad or bad.get('Q') is _INDEFINITE_Q:
            before = filt.mean.copy(), filt.cov.copy()
            with pytest.raises(ValueError, match=r'^(y rejected: NIS|Q is not positive semi-definite)'):
                filt.step(np.array([bad.get('y', y)]), u, Q=bad.get('Q'))
            assert np.array_equal(filt.mean, before[0]) and np.array_equal(filt.cov, before[1])
        taken_Q = None if bad.get('Q') is _INDEFINITE_Q else bad.get('Q')
        estimate = filt.step(np.array([y + truth_offset]), u, Q=taken_Q)
        np.linalg.cholesky(estimate.cov)                 # published covariances are positive definite
        assert BOUNDS.satisfied(estimate.mean), estimate.mean
        assert BOUNDS.satisfied(filt.mean)
        if name != 'ukf':
            window = filt.window()
            assert BOUNDS.tiled(window.means.shape[0]).satisfied(window.means.reshape(-1))
            # The published block (M = 1 publishes the UKF step, equal to the window's newest block up to
            # rounding when no bound is active).
            np.testing.assert_allclose(window.means[-1], estimate.mean, rtol=0, atol=1e-12)
    if name == 'ukf':
        assert fx.smallest_c >= 0.0                    # sigma points are clipped before fx


# The instance (mean, upper triangle of the covariance row by row) a fuzzed window produced, exact.
DEGENERATE_MEAN = [0.8915188761214017, -5.645163319113634, -3.5449335102962563, 0.32715171284514044,
    -6.393624525607663, -3.5449335102962563, -0.3131262672780295, -5.8274504224777095, -3.5449335102962567]
DEGENERATE_COV_UPPER = [0.0006063874956098734, -0.001106036859916379, 0.002871924765141342, 0.0004953949080245012,
    -0.00048708455209993656, 0.002871924765141342, 0.00044652379449372157, -0.0009896411616388935,
    0.002871924765141343, 0.03453975082486574, -0.06585254798146682, 0.0023452796338307175, 0.020143012633227667,
    -0.06585254798146682, 0.004357993380667172, 0.031666516290108936, -0.06585254798146684, 0.48843507773880734,
    -0.003711757064609707, 0.040472400713350835, 0.48843507773880734, 0.00033536084250443106, -0.0449986172784358,
    0.48843507773880745, 0.0007302679121171203, 0.0015248989642884358, -0.003711757064609707, 0.0008824363573313732,
    0.0021744174676960847, -0.003711757064609707, 0.02927557522646121, 0.040472400713350835, 0.004450835150332641,
    0.0221933275144669, 0.04047240071335084, 0.48943507773880734, 0.00033536084250443106, -0.045173606787194516,
    0.48943507773880746, 0.0013280360994402367, 0.004392150260093, 0.0003353608425044315, 0.030304806863587837,
    -0.04517360678719453, 0.49043507773880757]


def test_a_weakly_active_bound_does_not_stall_the_projection():
    """Found by the fuzz test: a window's three c components share one mean; at the optimum all sit on 0
    with one multiplier ~ 0, which the active-set projection used to release and re-hold until it gave up
    (ValueError). The result must be the bound-constrained optimum (against scipy's lsq_linear)."""
    from scipy.optimize import lsq_linear
    m = np.array(DEGENERATE_MEAN)
    P = np.zeros((9, 9))
    P[np.triu_indices(9)] = DEGENERATE_COV_UPPER
    P = P + np.triu(P, 1).T
    bounds = BOUNDS.tiled(3)
    got = project_mean(m, P, bounds)
    # min |L^-1 (x - m)|^2 with P = L L^T: a bounded linear least-squares problem.
    L_inv = np.linalg.inv(np.linalg.cholesky(P))
    reference = lsq_linear(L_inv, L_inv @ m, bounds=(bounds.lower, bounds.upper), tol=1e-14, method='bvls').x
    objective = lambda x: float((x - m) @ np.linalg.solve(P, x - m))   # noqa: E731
    assert bounds.satisfied(got)
    assert objective(got) <= objective(reference) * (1 + 1e-9)
    np.testing.assert_allclose(got, reference, rtol=0, atol=1e-6)


# ---- the window estimate is the constrained optimum of the joint posterior --------------------------------
@pytest.mark.parametrize('name', ['rukf', 'irukf', 'irukf M=1'])
@pytest.mark.parametrize('measurement', ['hx', 'matrix'])
def test_window_projection_is_project_mean_on_the_joint_posterior(name, measurement):
    us, ys = cart_data(150, seed=2)
    kw = common(measurement)
    kw['x0'] = np.array([0.0, 0.0, -0.3])             # a prior outside the bounds: they are active at first
    filt = FILTERS[name](bounds=BOUNDS, **kw)
    active = 0
    for y, u in zip(ys, us):
        free = unconstrained_twin(filt)                # the same state, this one step unconstrained
        estimate = filt.step(y, u)
        free.step(y, u)
        posterior = free.window()
        length = posterior.means.shape[0]
        expected = project_mean(posterior.means.reshape(-1), posterior.cov, BOUNDS.tiled(length))
        window = filt.window()
        np.testing.assert_allclose(window.means.reshape(-1), expected, rtol=0, atol=1e-10)
        np.testing.assert_allclose(window.cov, posterior.cov, rtol=0, atol=1e-12)   # the covariance is kept
        np.testing.assert_allclose(estimate.mean, expected[-3:], rtol=0, atol=1e-10)
        np.testing.assert_allclose(estimate.cov, posterior.cov[-3:, -3:], rtol=0, atol=1e-12)
        active += not np.allclose(expected, posterior.means.reshape(-1), rtol=0, atol=1e-12)
    assert active >= 3                                 # the bounds were active


def test_ukf_projects_its_filtered_mean_in_its_covariance_metric():
    # c measured directly (with position), by readings that pull it below its bound now and then.
    rng = np.random.default_rng(4)
    kw = dict(common('matrix'), measurement_matrix=np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
              R=np.diag([0.05 ** 2, 0.1 ** 2]))
    filt = UnscentedKalmanFilter(bounds=BOUNDS, **kw)
    active = 0
    for u in rng.uniform(-2.0, 2.0, 150):
        y = np.array([rng.normal(0.0, 0.1), rng.normal(-0.05, 0.2)])
        free = copy.deepcopy(filt)
        free.bounds = None
        filt.step(y, float(u))
        # Unconstrained update from the same state, with the same clipped sigma points before fx.
        clipped = _clipped_fx_filter(free)
        clipped.step(y, float(u))
        expected = project_mean(clipped.mean, clipped.cov, BOUNDS)
        np.testing.assert_allclose(filt.mean, expected, rtol=0, atol=1e-12)
        np.testing.assert_allclose(filt.cov, clipped.cov, rtol=0, atol=1e-14)
        active += not np.array_equal(expected, clipped.mean)
    assert active >= 3


def _clipped_fx_filter(filt):
    """``filt`` (unbounded) with an fx that clips c at 0 itself: the bounded UKF's time update."""
    def fx(X, u):
        X = X.copy()
        X[2] = np.maximum(X[2], 0.0)
        return cart_fx(X, u)
    filt._fx = fx
    return filt


# ---- the friction estimator: constrain_alpha on a wrong-prior start-up ------------------------------------
def _motor_run(seconds, seed):
    rng = np.random.default_rng(seed)
    plant, encoder = MotorPlant(MotorParameters()), Encoder(4096)
    stamps = np.arange(1, int(round(seconds / 1e-3)) + 1) * 1e-3
    torques = 0.6 * np.sin(2 * np.pi * 0.5 * stamps) + 0.1 * rng.standard_normal(stamps.size)
    angles = np.empty(stamps.size)
    for k, torque in enumerate(torques):
        plant.advance(float(torque), 1e-3)
        angles[k] = encoder.measure(plant.theta)
    return stamps, angles, torques


@pytest.mark.parametrize('estimator,initial_alpha', [('ukf', (0.15, 0.1, 0.01)), ('rukf', (0.15, 0.1, 0.01)),
                                                     ('irukf', (0.6, 0.5, 0.05))])
def test_constrained_start_up_from_a_wrong_prior_is_closer_to_the_truth(estimator, initial_alpha):
    truth = np.array(MotorParameters().alpha)
    stamps, angles, torques = _motor_run(2.0, seed=1)
    results = {}
    for constrain in (False, True):
        config = FrictionEstimatorConfig(estimator=estimator, initial_alpha=initial_alpha, constrain_alpha=constrain)
        alpha = FrictionEstimator(config).run(stamps, angles, torques)[:, -6:-3]
        results[constrain] = (float(np.sqrt(np.mean(np.sum((alpha - truth) ** 2, axis=1)))), alpha.min())
    print(f'{estimator} prior {initial_alpha}: alpha RMS error unconstrained {results[False][0]:.4f} '
          f'(smallest alpha {results[False][1]:.3f}), constrained {results[True][0]:.4f} '
          f'(smallest {results[True][1]:.3f})')
    assert results[False][1] < 0.0                     # the unconstrained estimate goes negative
    assert results[True][1] >= 0.0
    assert results[True][0] < results[False][0]


def test_constrain_alpha_passes_the_bounds_to_the_filter():
    for estimator in ('ukf', 'rukf', 'irukf'):
        bounds = FrictionEstimator(FrictionEstimatorConfig(estimator=estimator, constrain_alpha=True)).filter.bounds
        np.testing.assert_array_equal(bounds.lower, [-np.inf, -np.inf, 0.0, 0.0, 0.0])
        np.testing.assert_array_equal(bounds.upper, np.full(5, np.inf))
        assert FrictionEstimator(FrictionEstimatorConfig(estimator=estimator, constrain_alpha=False)).filter.bounds \
            is None
    with pytest.raises(ValueError, match="constrain_alpha: expected a bool, got 'yes'"):
        FrictionEstimatorConfig(constrain_alpha='yes')
