"""Bad input raises ValueError naming the argument; lost positive definiteness is repaired and counted."""
import numpy as np
import pytest

from rukf_ros.estimation import IteratedWindowUKF, RecedingHorizonUKF, UnscentedKalmanFilter
from rukf_ros.estimation.filter_base import OutlierRejected

N, P = 3, 2
A = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 0.9]])
H = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def fx(X, u):
    return A @ X + (0.0 if u is None else 0.1 * np.sum(u))


def hx(X):
    return H @ X


GOOD = dict(fx=fx, hx=hx, Q=0.01 * np.eye(N), R=0.1 * np.eye(P), x0=np.zeros(N), P0=np.eye(N))
FILTERS = [pytest.param(UnscentedKalmanFilter, {}, id='UKF'),
           pytest.param(RecedingHorizonUKF, {'horizon': 3}, id='RUKF')]
ALL_FILTERS = FILTERS + [pytest.param(IteratedWindowUKF, {'horizon': 3, 'iterations': 3}, id='IRUKF'),
                         pytest.param(IteratedWindowUKF, {'horizon': 1, 'iterations': 1}, id='IRUKF-M1')]
NAN, INF = float('nan'), float('inf')
NOT_SYMMETRIC = np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
INDEFINITE = np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
SINGULAR = np.diag([1.0, 1.0, 0.0])


@pytest.mark.parametrize('cls,extra', FILTERS)
@pytest.mark.parametrize('name,value', [
    ('x0', np.array([0.0, NAN, 0.0])), ('x0', np.array([0.0, INF, 0.0])), ('x0', np.zeros(2)),
    ('x0', np.zeros((3, 1))), ('x0', 'abc'), ('x0', np.zeros(0)),
    ('P0', NOT_SYMMETRIC), ('P0', INDEFINITE), ('P0', SINGULAR), ('P0', np.eye(2)), ('P0', np.full((3, 3), NAN)),
    ('Q', NOT_SYMMETRIC), ('Q', INDEFINITE), ('Q', np.eye(4)), ('Q', np.diag([1.0, INF, 1.0])),
    ('R', np.array([[1.0, 0.2], [0.0, 1.0]])), ('R', np.array([[1.0, 2.0], [2.0, 1.0]])), ('R', np.zeros((2, 2))),
    ('R', np.array([[NAN, 0.0], [0.0, 1.0]])),
    ('dQ', INDEFINITE), ('dQ', np.eye(2)),
    ('alpha', 0.0), ('alpha', -0.5), ('alpha', NAN), ('beta', INF), ('kappa', -3.0), ('kappa', NAN),
    ('fx', None), ('hx', 'not callable'), ('nis_gate', 0.0), ('nis_gate', -1.0), ('nis_gate', NAN),
])
def test_bad_constructor_argument_is_named(cls, extra, name, value):
    kwargs = {**GOOD, **extra, name: value}
    with pytest.raises(ValueError, match=name):
        cls(**kwargs)


@pytest.mark.parametrize('horizon', [0, -1, 2.5, True, '4', None])
def test_bad_horizon_is_named(horizon):
    with pytest.raises(ValueError, match='horizon'):
        RecedingHorizonUKF(**GOOD, horizon=horizon)


def test_singular_process_noise_is_allowed():
    """Q = 0 on some states (deterministic parameters) is a legitimate model: semi-definite is enough."""
    filt = RecedingHorizonUKF(**{**GOOD, 'Q': SINGULAR}, horizon=2)
    for _ in range(5):
        filt.step(np.array([0.1, 0.2]))
    assert np.isfinite(filt.mean).all()


@pytest.mark.parametrize('cls,extra', FILTERS)
@pytest.mark.parametrize('kwargs,name', [
    (dict(y=np.array([NAN, 0.0])), 'y'), (dict(y=np.array([0.0, INF])), 'y'), (dict(y=np.zeros(3)), 'y'),
    (dict(y=np.zeros((2, 1))), 'y'), (dict(y=0.0), 'y'), (dict(y=None), 'y'), (dict(y=[]), 'y'), (dict(y='ab'), 'y'),
    (dict(y=np.zeros(2), u=NAN), 'u'), (dict(y=np.zeros(2), u=np.float64(INF)), 'u'),
    (dict(y=np.zeros(2), u=np.array([1.0, NAN])), 'u'), (dict(y=np.zeros(2), u=(0.3, INF)), 'u'),
    (dict(y=np.zeros(2), u=[[1.0], [NAN]]), 'u'),
    (dict(y=np.zeros(2), Q=np.eye(2)), 'Q'), (dict(y=np.zeros(2), Q=np.diag([1.0, NAN, 1.0])), 'Q'),
    (dict(y=np.zeros(2), Q=NOT_SYMMETRIC), 'Q'), (dict(y=np.zeros(2), Q=-np.eye(3)), 'Q'),
])
def test_bad_step_argument_is_named_and_leaves_the_state_alone(cls, extra, kwargs, name):
    filt = cls(**GOOD, **extra)
    filt.step(np.array([0.3, -0.1]), 0.5)
    before = (filt.mean.copy(), filt.cov.copy(), filt.last_nis)
    with pytest.raises(ValueError, match=rf'^{name}\b'):
        filt.step(**kwargs)
    np.testing.assert_array_equal(filt.mean, before[0])
    np.testing.assert_array_equal(filt.cov, before[1])
    assert filt.last_nis == before[2]
    filt.step(np.array([0.3, -0.1]), 0.5)  # still usable


@pytest.mark.parametrize('cls,extra', FILTERS)
def test_declared_input_shape_is_enforced(cls, extra):
    filt = cls(**GOOD, **extra, u_shape=(2,))
    filt.step(np.zeros(2), np.array([0.1, 0.2]))
    for bad in (np.zeros(3), np.zeros((2, 1)), 0.5, None, 'torque'):
        with pytest.raises(ValueError, match=r'^u\b'):
            filt.step(np.zeros(2), bad)


@pytest.mark.parametrize('cls,extra', FILTERS)
def test_opaque_non_numeric_input_is_forwarded(cls, extra):
    seen = []

    def fx_with_mode(X, u):
        seen.append(u)
        return A @ X
    filt = cls(**{**GOOD, 'fx': fx_with_mode}, **extra)
    filt.step(np.zeros(2), {'mode': 'coast'})
    assert seen[-1] == {'mode': 'coast'}


@pytest.mark.parametrize('cls,extra', FILTERS)
@pytest.mark.parametrize('bad_model,name', [
    (dict(fx=lambda X, u: X * NAN), 'fx'), (dict(fx=lambda X, u: X[:2]), 'fx'),
    (dict(fx=lambda X, u: X.tolist()), 'fx'),
    (dict(hx=lambda X: np.full((2, X.shape[1]), INF)), 'hx'), (dict(hx=lambda X: X), 'hx'),
])
def test_bad_model_output_is_reported_not_propagated(cls, extra, bad_model, name):
    filt = cls(**{**GOOD, **bad_model}, **extra)
    with pytest.raises(ValueError, match=rf'^{name}\b'):
        filt.step(np.zeros(2))
    np.testing.assert_array_equal(filt.mean, GOOD['x0'])
    np.testing.assert_array_equal(filt.cov, GOOD['P0'])


@pytest.mark.parametrize('cls,extra', FILTERS)
def test_bad_reset_and_batch_arguments_are_named(cls, extra):
    filt = cls(**GOOD, **extra)
    with pytest.raises(ValueError, match='x0'):
        filt.reset(x0=np.array([NAN, 0.0, 0.0]))
    with pytest.raises(ValueError, match='P0'):
        filt.reset(P0=INDEFINITE)
    with pytest.raises(ValueError, match='ys'):
        filt.filter(np.zeros((5, 3)))
    with pytest.raises(ValueError, match='us'):
        filt.filter(np.zeros((5, 2)), us=[0.0] * 4)
    with pytest.raises(ValueError, match='Qs'):
        filt.filter(np.zeros((5, 2)), Qs=np.zeros((4, 3, 3)))


@pytest.mark.parametrize('cls,extra', FILTERS)
def test_nis_gate_rejects_outliers_and_keeps_the_state(cls, extra):
    gated = cls(**GOOD, **extra, nis_gate=25.0)
    plain = cls(**GOOD, **extra)
    rng = np.random.default_rng(3)
    for _ in range(20):
        y = 0.3 * rng.standard_normal(P)
        gated.step(y, 0.1)
        plain.step(y, 0.1)
    before = gated.mean.copy()
    with pytest.raises(ValueError, match=r'^y rejected as an outlier: NIS'):
        gated.step(np.array([1e3, 0.0]), 0.1)
    np.testing.assert_array_equal(gated.mean, before)
    np.testing.assert_array_equal(gated.mean, plain.mean)  # the gate never touched the accepted ones
    est = plain.step(np.array([1e3, 0.0]), 0.1)            # ungated: absorbed, finite
    assert np.isfinite(est.mean).all() and plain.last_nis > 25.0


# ---- lost positive definiteness -----------------------------------------------------------------------

def saturating_fx(X, u):
    """A hard stop at |x| <= 1: sigma points beyond it all land on the stop, so their spread is zero."""
    return np.clip(X, -1.0, 1.0)


@pytest.mark.parametrize('cls,extra', FILTERS)
def test_collapsed_covariance_is_repaired_counted_and_never_nan(cls, extra):
    """With Q = 0 and every sigma point saturated, the predicted covariance is exactly zero."""
    rng = np.random.default_rng(0)
    filt = cls(fx=saturating_fx, hx=hx, Q=np.zeros((N, N)), R=1e-6 * np.eye(P), x0=np.full(N, 5.0),
               P0=0.01 * np.eye(N), **extra)
    for _ in range(600):
        est = filt.step(np.array([1.0, 1.0]) + 1e-3 * rng.standard_normal(P))
        assert np.isfinite(est.mean).all() and np.isfinite(est.cov).all()
        assert np.isfinite(filt.last_nis)
    assert filt.repair_count > 0
    assert np.linalg.eigvalsh(filt.cov).min() >= -1e-12
    np.testing.assert_allclose(filt.mean[[0, 2]], 1.0, atol=1e-2)


GROSSLY_INDEFINITE = np.array([[1.0, 5.0, 0.0], [5.0, 1.0, 0.0], [0.0, 0.0, 1.0]])   # eigenvalue -4


def _state(filt):
    return filt.mean.copy(), filt.cov.copy(), filt.last_nis, filt.repair_count


def _assert_unchanged(filt, before):
    np.testing.assert_array_equal(filt.mean, before[0])
    np.testing.assert_array_equal(filt.cov, before[1])
    assert filt.last_nis == before[2] and filt.repair_count == before[3]


@pytest.mark.parametrize('cls,extra', ALL_FILTERS)
@pytest.mark.parametrize('Q', [INDEFINITE, GROSSLY_INDEFINITE, np.diag([1.0, 1.0, -1e-3])],
                         ids=['eigenvalue -1', 'eigenvalue -4', 'negative diagonal'])
def test_indefinite_per_step_noise_is_refused_like_the_constructors(cls, extra, Q):
    """A per-step Q is held to the constructor's rule (positive semi-definite): refused by name, state unchanged,
    and the filter runs on as if the step had not been asked for."""
    filt, twin = cls(**GOOD, **extra), cls(**GOOD, **extra)
    rng = np.random.default_rng(1)
    for k in range(40):
        y = rng.standard_normal(P)
        twin.step(y, 0.1)
        if k % 7 == 3:
            before = _state(filt)
            with pytest.raises(ValueError, match=r'^Q is not positive semi-definite \(smallest eigenvalue -'):
                filt.step(y, 0.1, Q=Q)
            _assert_unchanged(filt, before)
        filt.step(y, 0.1)
        np.testing.assert_array_equal(filt.mean, twin.mean)
    assert filt.repair_count == 0


@pytest.mark.parametrize('cls,extra', ALL_FILTERS)
def test_semi_definite_per_step_noise_is_accepted(cls, extra):
    """Singular Q (a deterministic state) and an eigenvalue rounding left slightly below zero pass, as in the
    constructor (tolerance 1e-9 of the largest entry)."""
    eigenvalues, eigenvectors = np.linalg.eigh(GOOD['Q'] + 0.02 * np.ones((N, N)))
    eigenvalues[0] = -1e-12 * eigenvalues[-1]
    rounded = (eigenvectors * eigenvalues) @ eigenvectors.T
    rounded = 0.5 * (rounded + rounded.T)
    filt = cls(**GOOD, **extra)
    for Q in (SINGULAR, np.zeros((N, N)), rounded):
        est = filt.step(np.array([0.1, 0.2]), 0.1, Q=Q)
        assert np.isfinite(est.mean).all()


@pytest.mark.parametrize('cls,extra', ALL_FILTERS)
def test_a_read_only_per_step_noise_is_checked_once_and_then_trusted(cls, extra):
    """The filter remembers the last per-step Q it checked when it cannot change (a read-only array owning its
    data): a stream at one off-nominal rate pays the check once. A writable array is checked every step."""
    filt = cls(**GOOD, **extra)
    Q = 0.02 * np.eye(N)
    Q.flags.writeable = False
    first = filt._process_cov(Q)
    assert filt._process_cov(Q) is first
    np.testing.assert_array_equal(first, Q)
    writable = GROSSLY_INDEFINITE.copy()
    writable[0, 1] = writable[1, 0] = 0.0
    filt._process_cov(writable)
    writable[0, 1] = writable[1, 0] = 5.0                # changed in place: checked again, and refused
    with pytest.raises(ValueError, match=r'^Q is not positive semi-definite'):
        filt._process_cov(writable)


@pytest.mark.parametrize('cls,extra', ALL_FILTERS)
@pytest.mark.parametrize('y', [np.array([1e200, 0.0]), np.array([0.0, -1e160]), np.array([1e20, 0.0])],
                         ids=['1e200', '-1e160', '1e20'])
def test_a_measurement_beyond_what_the_covariance_can_represent_is_refused_without_a_gate(cls, extra, y):
    """No nis_gate set: a measurement 1e15 standard deviations off (NIS > 1e30, or overflowing to inf) is still
    refused -- OutlierRejected, a ValueError naming y -- and the state is unchanged."""
    filt = cls(**GOOD, **extra)
    assert filt.nis_gate is None
    filt.step(np.array([0.3, -0.1]), 0.5)
    before = _state(filt)
    with pytest.raises(OutlierRejected, match=r'^y rejected: NIS \S+ is beyond what the covariance can represent'):
        filt.step(y, 0.5)
    _assert_unchanged(filt, before)
    est = filt.step(np.array([1e3, 0.0]), 0.5)        # a large but representable innovation is absorbed
    assert np.isfinite(est.mean).all() and 1e5 < filt.last_nis <= 1e30


@pytest.mark.parametrize('cls,extra', FILTERS)
def test_well_posed_runs_need_no_repair(cls, extra):
    filt = cls(**GOOD, **extra)
    rng = np.random.default_rng(2)
    for _ in range(500):
        filt.step(rng.standard_normal(P), 0.1)
    assert filt.repair_count == 0


def _sine_fx(X, u):
    return np.vstack([X[0] + 0.1 * X[1], X[1] + 0.1 * np.sin(X[0]), 0.9 * X[2]])


@pytest.mark.parametrize('cls,extra', ALL_FILTERS)
@pytest.mark.parametrize('model', ['linear', 'sine'])
@pytest.mark.parametrize('prior_variance', [1e14, 1e16, 1e20])
def test_every_published_covariance_is_positive_definite_even_from_a_very_wide_prior(cls, extra, model,
                                                                                       prior_variance):
    """P0 = 1e16 I against R = 0.01: the update P - K P_yy K^T cancels 18 digits, and the RUKF and the iterated
    filter published covariances with eigenvalues down to -2 (the UKF at P0 = 1e20). Every published covariance
    is now positive definite (its Cholesky factorisation succeeds) -- repaired and counted where rounding broke
    it -- or the step is refused by a ValueError with the state unchanged."""
    fx_ = fx if model == 'linear' else _sine_fx
    filt = cls(fx=fx_, hx=hx, Q=0.01 * np.eye(N), R=0.01 * np.eye(P), x0=np.zeros(N), P0=prior_variance * np.eye(N),
               **extra)
    rng = np.random.default_rng(0)
    published = 0
    for _ in range(200):
        before = _state(filt)
        try:
            est = filt.step(rng.standard_normal(P))
        except ValueError:                               # (repair_count also counts a refused step's repairs)
            np.testing.assert_array_equal(filt.mean, before[0])
            np.testing.assert_array_equal(filt.cov, before[1])
            continue
        published += 1
        np.linalg.cholesky(est.cov)                      # raises LinAlgError if not positive definite
        assert np.isfinite(est.mean).all()
    assert published > 0


# ---- block linear algebra (estimation.linalg) -------------------------------------------------------------
def test_block_cholesky_factors_every_block_and_repairs_each_on_its_own():
    from rukf_ros.estimation.linalg import block_cholesky, block_diagonal, block_view, repair_covariance

    rng = np.random.default_rng(5)
    roots = rng.normal(size=(3, 4, 4))
    blocks = roots @ roots.transpose(0, 2, 1) + 0.1 * np.eye(4)
    matrix = block_diagonal(blocks)
    assert np.array_equal(block_view(matrix, 3, 4), blocks) and np.count_nonzero(matrix) == 3 * 16
    result = block_cholesky(matrix, 3, 4, lambda cov: pytest.fail('nothing to repair'))
    assert result.repaired is None
    np.testing.assert_allclose(result.factors @ result.factors.transpose(0, 2, 1), blocks, atol=1e-12)
    assert np.array_equal(block_view(result.block_factor, 3, 4), result.factors)

    # The middle block loses definiteness: that one is repaired, the others are factored as they are.
    broken = blocks.copy()
    broken[1] = -np.eye(4)
    calls = []

    def factor_block(cov):
        """The filters' rule: the block as it is when it factorises, else repaired."""
        calls.append(cov.copy())
        if np.linalg.eigvalsh(cov)[0] > 0:
            return cov, np.linalg.cholesky(cov)
        return repair_covariance(cov)
    result = block_cholesky(block_diagonal(broken), 3, 4, factor_block)
    assert len(calls) == 3 and result.repaired is not None
    assert np.array_equal(result.repaired[[0, 2]], blocks[[0, 2]])
    assert np.linalg.eigvalsh(result.repaired[1])[0] > 0
    np.testing.assert_allclose(result.factors @ result.factors.transpose(0, 2, 1), result.repaired, atol=1e-12)
    assert np.array_equal(block_view(result.block_factor, 3, 4), result.factors)
    assert np.count_nonzero(result.block_factor) == np.count_nonzero(result.factors)


def test_block_view_below_the_diagonal_writes_the_matrix():
    from rukf_ros.estimation.linalg import block_view

    matrix = np.eye(6)
    block_view(matrix, 2, 2, row_offset=2)[...] = [[[1, 2], [3, 4]], [[5, 6], [7, 8]]]
    np.testing.assert_array_equal(matrix[2:4, 0:2], [[1, 2], [3, 4]])
    np.testing.assert_array_equal(matrix[4:6, 2:4], [[5, 6], [7, 8]])
