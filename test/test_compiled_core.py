"""The compiled estimation core (rukf_ros.motor_estimator.compiled) against the numpy reference it transcribes,
and its window algebra against an independent Kalman filter + RTS smoother.

Agreement is required to 1e-10 (relative to the quantity's scale) on everything that reaches an output: the
filtered means and covariances, the windows (means and joint covariance), NIS and innovations, repairs, gate
and reset decisions, and the published rows -- over the reference bag's 20 000 samples of the paper's task,
with omega_s estimated, with bounds active, across a retune, with gated and repaired steps.
"""
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from ros_helpers import REPO

from rukf_ros.bag.reader import BagReader
from rukf_ros.bag_tools.estimator_run import ReplaySettings, run_estimator
from rukf_ros.dynamics.process_model import MotorProcessModel
from rukf_ros.estimation.constraints import Bounds
from rukf_ros.estimation.filter_base import OutlierRejected
from rukf_ros.motor_estimator import compiled
from rukf_ros.motor_estimator.compiled import algebra, kernels
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig

pytestmark = pytest.mark.skipif(not compiled.available(), reason=compiled.unavailable_reason())

REFERENCE_BAG = REPO / 'bags' / 'reference_run'
TOLERANCE = 1e-10


@pytest.fixture(scope='module')
def bag_inputs():
    """(stamps, angles, applied torques) of the reference bag's encoder: 20 000 samples of the paper's task."""
    series = BagReader(REFERENCE_BAG).joint_states(['/motor/encoder'])['/motor/encoder']
    return (series.stamp.tolist(), series.column('position', 'motor_joint').tolist(),
            series.column('effort', 'motor_joint').tolist())


def pair(estimator, **settings):
    """The same configuration on both backends."""
    return tuple(FrictionEstimator(FrictionEstimatorConfig(estimator=estimator, backend=backend, **settings))
                 for backend in ('reference', 'compiled'))


def close(reference, compiled_value, what):
    reference, compiled_value = np.asarray(reference), np.asarray(compiled_value)
    scale = max(1.0, float(np.max(np.abs(reference)))) if reference.size else 1.0
    error = float(np.max(np.abs(reference - compiled_value))) if reference.size else 0.0
    assert reference.shape == compiled_value.shape, what
    assert error <= TOLERANCE * scale, f'{what}: compiled differs by {error:.3g} (scale {scale:.3g})'
    return error


def compare_filters(ref, com, what):
    close(ref.mean, com.mean, f'{what}: mean')
    close(ref.cov, com.cov, f'{what}: covariance')
    close(ref.last_nis, com.last_nis, f'{what}: NIS')
    close(ref.last_innovation, com.last_innovation, f'{what}: innovation')
    assert ref.repair_count == com.repair_count, f'{what}: repairs'


def run_both(pair_, stamps, angles, torques, *, window_every=0, what=''):
    """Step both estimators through the samples, comparing after every step; the rows (T, 12) of each."""
    ref, com = pair_
    rows = [], []
    for k, sample in enumerate(zip(stamps, angles, torques)):
        rows[0].append(ref.step_values(*sample))
        rows[1].append(com.step_values(*sample))
        compare_filters(ref.filter, com.filter, f'{what} sample {k}')
        if window_every and k % window_every == 0:
            compare_windows(ref.filter, com.filter, f'{what} sample {k}')
    return np.array(rows[0]), np.array(rows[1])


def compare_windows(ref, com, what):
    a, b = ref.window(), com.window()
    close(a.means, b.means, f'{what}: window means')
    close(a.cov, b.cov, f'{what}: window covariance')


@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
def test_every_filter_equals_the_reference_over_the_reference_bag(bag_inputs, estimator):
    stamps, angles, torques = bag_inputs
    a, b = run_both(pair(estimator), stamps, angles, torques, window_every=0 if estimator == 'ukf' else 97,
                    what=estimator)
    close(a, b, f'{estimator}: published rows')
    assert len(a) == 20000


@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
def test_omega_s_estimated_with_active_bounds_equals_the_reference(bag_inputs, estimator):
    """The 6-state layout (log omega_s) from the biased start, with alpha >= 0: bounds are active on the way,
    so the projection runs (its use is checked, not assumed)."""
    stamps, angles, torques = (values[:6000] for values in bag_inputs)
    ref, com = pair(estimator, estimate_omega_s=True, constrain_alpha=True, omega_s=0.01)
    projections = []
    project = com.filter._project
    com.filter._project = lambda *args: projections.append(1) or project(*args)
    for k, sample in enumerate(zip(stamps, angles, torques)):
        ref.step(*sample)
        com.step(*sample)
        compare_filters(ref.filter, com.filter, f'{estimator} sample {k}')
        if estimator != 'ukf' and k % 50 == 0:
            compare_windows(ref.filter, com.filter, f'{estimator} sample {k}')
    if estimator != 'ukf':   # (the UKF's clipped sigma points keep its updates inside: see the next test)
        assert len(projections) >= 3, 'bounds were hardly active: the test would not see the projection'


@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
def test_a_bound_the_motion_presses_against_equals_the_reference(bag_inputs, estimator):
    """omega <= 0.5 rad/s on a run that turns at 6 rad/s: the sigma points are clipped (UKF) and the updates
    leave the bound at nearly every step, so the projection runs all the time."""
    stamps, angles, torques = (values[:1500] for values in bag_inputs)
    classes = compiled.filter_classes('compiled')
    reference = compiled.filter_classes('reference')
    model = MotorProcessModel()
    common = dict(fx=model, measurement_matrix=model.measurement_matrix, Q=model.process_noise(), R=np.array([[1e-6]]),
                  x0=np.array([0.0, 0.0, 0.3, 0.2, 0.02]), P0=np.diag([1e-4, 1e-2, 0.09, 0.04, 4e-4]),
                  bounds=Bounds.on(5, upper={1: 0.5}))
    extra = {} if estimator == 'ukf' else dict(horizon=4)
    mine, theirs = classes[estimator](**common, **extra), reference[estimator](**common, **extra)
    assert mine.compiled
    projections = []
    project = mine._project
    mine._project = lambda *args: projections.append(1) or project(*args)
    previous = stamps[0] - 1e-3
    for k, (stamp, angle, torque) in enumerate(zip(stamps, angles, torques)):
        for f in (mine, theirs):
            f.step(np.array([angle]), u=(torque, stamp - previous))
        previous = stamp
        compare_filters(theirs, mine, f'{estimator} sample {k}')
        if estimator != 'ukf' and k % 25 == 0:
            compare_windows(theirs, mine, f'{estimator} sample {k}')
    assert len(projections) > 100


@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
def test_retune_gate_and_irregular_intervals_equal_the_reference(bag_inputs, estimator):
    """A retune mid-run, a NIS gate that rejects some samples (the same ones, state unchanged) and stamps off the
    nominal interval (a per-step Q, substeps over a long gap)."""
    stamps, angles, torques = (list(values[:3000]) for values in bag_inputs)
    for k in range(1500, 1510):                         # a 10-sample gap: one 11 ms step, 11 substeps
        stamps[k] = None
    ref, com = pair(estimator, horizon=3, iterations=3)
    gate = 6.0
    rejected = [], []
    for k, sample in enumerate(zip(stamps, angles, torques)):
        if sample[0] is None:
            continue
        if k == 1000:
            for est in (ref, com):
                est.retune(est.config.replace(velocity_noise_density=0.05, measurement_variance=2e-6))
        if k == 200:
            ref.filter.nis_gate = com.filter.nis_gate = gate
        for est, rejected_ in zip((ref, com), rejected):
            try:
                est.step(*sample)
            except OutlierRejected:
                rejected_.append(k)
        compare_filters(ref.filter, com.filter, f'{estimator} sample {k}')
    assert rejected[0] == rejected[1] and rejected[0], 'both must reject the same (some) samples'


@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
def test_repaired_covariances_equal_the_reference(bag_inputs, estimator):
    """A filtered covariance that lost definiteness (one eigenvalue -1e-9, as rounding leaves it after a
    near-deterministic update): the next step repairs it (eigenvalue floor) on both paths, counts it, and goes
    on with the same numbers."""
    stamps, angles, torques = (values[:300] for values in bag_inputs)
    ref, com = pair(estimator)
    for k, sample in enumerate(zip(stamps, angles, torques)):
        if k == 150:
            cov = np.array(ref.filter.cov)
            eigenvalues, eigenvectors = np.linalg.eigh(cov)
            eigenvalues[0] = -1e-9
            broken = (eigenvectors * eigenvalues) @ eigenvectors.T
            for f in (ref.filter, com.filter):
                f._commit(np.array(f.mean), broken.copy(), f.last_nis, np.array(f.last_innovation))
        ref.step(*sample)
        com.step(*sample)
        compare_filters(ref.filter, com.filter, f'{estimator} sample {k}')
    assert com.filter.repair_count >= 1


def test_the_two_paths_alternate_on_one_state(bag_inputs):
    """A compiled filter stepped by the reference code every third step (the state representation is shared)
    equals a reference run."""
    stamps, angles, torques = (values[:600] for values in bag_inputs)
    ref, com = pair('irukf')
    reference_step = type(ref.filter).step
    for k, (stamp, angle, torque) in enumerate(zip(stamps, angles, torques)):
        ref.step(stamp, angle, torque)
        if k % 3 == 2:
            dt = stamp - com.last_stamp
            reference_step(com.filter, np.array([angle]), u=(torque, dt), Q=com._process_noise(dt))
            com._last_stamp = stamp
        else:
            com.step(stamp, angle, torque)
        compare_filters(ref.filter, com.filter, f'sample {k}')
    compare_windows(ref.filter, com.filter, 'end')


def test_published_rows_and_reset_decisions_through_the_input_rules_equal_the_reference():
    """The replay path (the node's input rules: stamps, resets, torque pairing) over the reference bag with
    glitches added: a backward stamp, a time jump (a reset) and an angle outlier; the same rows, drops and
    resets."""
    reader = BagReader(REFERENCE_BAG)
    series = reader.joint_states(['/motor/encoder', '/motor/torque_command'])
    encoder, torque = series['/motor/encoder'], series['/motor/torque_command']
    count = 5000
    encoder = _head(encoder, count)
    torque = _head(torque, count)
    encoder.stamp_ns[1200] = encoder.stamp_ns[1100]                 # backward
    encoder.stamp_ns[3000:] += 500_000_000                          # a jump past time_jump_threshold: reset
    encoder.stamp[:] = encoder.stamp_ns * 1e-9
    encoder.position[2000, 0] += 50.0                               # an outlier
    results = [run_estimator(encoder, torque, FrictionEstimatorConfig(backend=backend), ReplaySettings())
               for backend in ('reference', 'compiled')]
    a, b = results
    assert a.resets == b.resets >= 1
    assert a.dropped == b.dropped and sum(a.dropped.values()) >= 1
    assert np.array_equal(a.encoder_index, b.encoder_index)
    for name in ('theta', 'omega', 'friction_torque', 'theta_std', 'omega_std', 'friction_std', 'alpha',
                 'alpha_std'):
        close(getattr(a, name), getattr(b, name), name)


def _head(series, count):
    """The first ``count`` messages of a JointStateSeries, as writable copies."""
    import dataclasses
    values = {}
    for field in dataclasses.fields(series):
        value = getattr(series, field.name)
        values[field.name] = value[:count].copy() if isinstance(value, np.ndarray) else value
    return type(series)(**values)


def test_a_non_finite_model_output_is_refused_alike_and_changes_nothing():
    ref, com = pair('irukf')
    for est in (ref, com):
        est.step(0.0, 0.0, 0.1)
    before = com.filter.mean.copy(), com.filter.cov.copy()
    messages = []
    for est in (ref, com):
        with pytest.raises(ValueError) as caught:
            est.filter.step(np.array([0.0]), u=(1e308, 0.05))
        messages.append(str(caught.value))
    assert messages[0] == messages[1]
    assert np.array_equal(com.filter.mean, before[0]) and np.array_equal(com.filter.cov, before[1])


def test_user_models_run_on_the_reference_path():
    """A filter class of the compiled backend given a model it does not cover (a user's fx) steps exactly as the
    reference class."""
    classes = compiled.filter_classes('compiled')
    reference = compiled.filter_classes('reference')
    A = np.array([[1.0, 0.01], [0.0, 0.98]])

    def fx(X, u):
        return A @ X + np.array([[0.0], [0.01 * u]])

    common = dict(fx=fx, measurement_matrix=np.array([[1.0, 0.0]]), Q=1e-4 * np.eye(2), R=np.array([[1e-2]]),
                  x0=np.zeros(2), P0=np.eye(2))
    for name in ('ukf', 'rukf', 'irukf'):
        mine, theirs = classes[name](**common), reference[name](**common)
        assert not mine.compiled
        for k in range(30):
            mine.step(np.array([math.sin(0.1 * k)]), u=1.0)
            theirs.step(np.array([math.sin(0.1 * k)]), u=1.0)
        assert np.array_equal(mine.mean, theirs.mean) and np.array_equal(mine.cov, theirs.cov)


# ---- the compiled window algebra against an independent Kalman filter + RTS smoother ------------------------------
def _kalman_rts(prior_mean, prior_cov, slopes, offsets, noises, ys, R):
    """Smoothed marginals of x[0..L] for x[j] = A_j x[j-1] + b_j + e_j, y[j] = x[j][0] + w (j >= 1): the textbook
    forward Kalman filter and Rauch-Tung-Striebel pass, written independently of the filters."""
    L, n = len(slopes), prior_mean.size
    H = np.eye(1, n)
    means_f, covs_f, means_p, covs_p = [prior_mean], [prior_cov], [None], [None]
    for j in range(L):
        m_p = slopes[j] @ means_f[-1] + offsets[j]
        P_p = slopes[j] @ covs_f[-1] @ slopes[j].T + noises[j]
        K = P_p @ H.T / (H @ P_p @ H.T + R)
        means_p.append(m_p)
        covs_p.append(P_p)
        means_f.append(m_p + (K * (ys[j] - H @ m_p)).ravel())
        covs_f.append((np.eye(n) - K @ H) @ P_p)
    means_s, covs_s = [means_f[-1]], [covs_f[-1]]
    for j in range(L - 1, -1, -1):
        G = covs_f[j] @ slopes[j].T @ np.linalg.inv(covs_p[j + 1])
        means_s.insert(0, means_f[j] + G @ (means_s[0] - means_p[j + 1]))
        covs_s.insert(0, covs_f[j] + G @ (covs_s[0] - covs_p[j + 1]) @ G.T)
    return np.array(means_s), np.array(covs_s)


@pytest.mark.parametrize('n, L, seed', [(2, 1, 0), (5, 4, 1), (6, 7, 2), (4, 12, 3)])
def test_compiled_window_conditioning_is_the_kalman_rts_smoother(n, L, seed):
    rng = np.random.default_rng(seed)
    slopes = np.eye(n) + 0.1 * rng.standard_normal((L, n, n))
    image_means = rng.standard_normal((L, n))
    points = rng.standard_normal((L, n))
    noises = np.array([_spd(rng, n, 0.1) for _ in range(L)])
    prior_mean, prior_cov = rng.standard_normal(n), _spd(rng, n, 1.0)
    ys = rng.standard_normal((L, 1))
    R = 0.3
    counter = np.zeros(1, dtype=np.int64)
    mean, cov, solved, status = kernels.condition_window(prior_mean, prior_cov, slopes, image_means, points, noises,
                                                         ys, R, 1.0, counter)
    assert status == algebra.OK and counter[0] == 0
    means, covs = kernels.conditioned_blocks(mean, cov, solved, n)
    offsets = image_means - np.einsum('jab,jb->ja', slopes, points)      # b_j = z_j - A_j point_j
    truth_means, truth_covs = _kalman_rts(prior_mean, prior_cov, slopes, offsets, noises, ys[:, 0], R)
    np.testing.assert_allclose(means, truth_means, rtol=0, atol=1e-9)
    np.testing.assert_allclose(covs, truth_covs, rtol=0, atol=1e-9)


def _spd(rng, n, scale):
    root = rng.standard_normal((n, n))
    return scale * (root @ root.T / n + np.eye(n))


def test_compiled_repair_equals_the_reference_repair():
    from rukf_ros.estimation.linalg import repair_covariance
    rng = np.random.default_rng(4)
    for size in (1, 3, 6):
        root = rng.standard_normal((size, size))
        matrix = root @ root.T - 2.0 * np.eye(size)                     # indefinite
        expected, _ = repair_covariance(matrix, 0.5)
        factor = np.empty((size, size))
        counter = np.zeros(1, dtype=np.int64)
        work = matrix.copy()
        assert kernels.factor_or_repair(work, 0.5, factor, counter) == algebra.OK and counter[0] == 1
        np.testing.assert_allclose(work, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
        np.testing.assert_allclose(factor @ factor.T, work, rtol=0, atol=1e-12 * np.abs(expected).max())


def test_without_numba_the_estimators_run_on_the_reference_path_and_say_so_once(tmp_path):
    """numba hidden (an import hook that refuses it): the compiled backend gives the reference classes, one
    warning names the reason, and an estimator still estimates."""
    hook = tmp_path / 'sitecustomize.py'
    hook.write_text('import sys\n'
                    'class _NoNumba:\n'
                    '    def find_spec(self, name, path=None, target=None):\n'
                    '        if name == "numba" or name.startswith("numba."):\n'
                    '            raise ImportError("numba hidden by the test")\n'
                    'sys.meta_path.insert(0, _NoNumba())\n')
    script = ('import logging; logging.basicConfig(level=logging.WARNING)\n'
              'from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator\n'
              'a = FrictionEstimator(); b = FrictionEstimator()\n'
              'print(type(a.filter).__name__, a.step(0.0, 0.001, 0.5).theta != 0.0)\n')
    env = dict(os.environ, PYTHONPATH=f'{tmp_path}{os.pathsep}{os.environ.get("PYTHONPATH", "")}')
    done = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ['IteratedWindowUKF', 'True']
    warnings = [line for line in done.stderr.splitlines() if 'numba cannot be imported' in line]
    assert len(warnings) == 1 and 'numba hidden by the test' in warnings[0], done.stderr


@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
def test_refused_steps_are_refused_alike_and_change_nothing(bag_inputs, estimator):
    """The refusals of a step, on both paths with the same message and the state unchanged, then both go on
    equal: an indefinite per-step Q (the constructor's rule) and, with no NIS gate, a measurement whose NIS is
    beyond what the covariance can represent (NIS > 1e30 or inf)."""
    stamps, angles, torques = (values[:400] for values in bag_inputs)
    ref, com = pair(estimator, horizon=3, iterations=3)
    indefinite = np.eye(5)
    indefinite[1, 2] = indefinite[2, 1] = 5.0
    refusals = {100: dict(y=np.array([1e200])), 200: dict(y=np.array([-1e20])),
                300: dict(y=np.array([0.0]), Q=indefinite)}
    for k, (stamp, angle, torque) in enumerate(zip(stamps, angles, torques)):
        if k in refusals:
            messages = []
            for est in (ref, com):
                before = np.array(est.filter.mean), np.array(est.filter.cov), est.filter.repair_count
                kwargs = dict(refusals[k])
                with pytest.raises(ValueError) as caught:
                    est.filter.step(kwargs.pop('y'), u=(torque, stamp - est.last_stamp), **kwargs)
                messages.append(str(caught.value))
                assert np.array_equal(est.filter.mean, before[0]) and np.array_equal(est.filter.cov, before[1])
                assert est.filter.repair_count == before[2]
            assert messages[0] == messages[1], messages
            assert messages[0].startswith('Q is not positive semi-definite' if k == 300 else 'y rejected: NIS')
        ref.step(stamp, angle, torque)
        com.step(stamp, angle, torque)
        compare_filters(ref.filter, com.filter, f'{estimator} sample {k}')



def test_a_published_covariance_rounding_broke_is_repaired_alike(bag_inputs):
    """A very wide prior on the angle (std 1e5 rad against the encoder's R ~ 2e-7: the first update cancels ~22
    digits) leaves the UKF's first filtered covariance indefinite: both paths repair it before publishing it
    (counted), so every published covariance is positive definite, and they stay equal. (The window filters
    from such a prior amplify the two paths' different rounding beyond 1e-10 -- as they do from std 1e3 without
    any repair -- so their repair is compared below on the matrices themselves.)"""
    stamps, angles, torques = (values[:200] for values in bag_inputs)
    ref, com = pair('ukf', initial_std=(1e5, 1.0, 0.1, 0.1, 0.01))
    for k, sample in enumerate(zip(stamps, angles, torques)):
        ref.step(*sample)
        com.step(*sample)
        compare_filters(ref.filter, com.filter, f'sample {k}')
        np.linalg.cholesky(com.filter.cov)
    assert com.filter.repair_count >= 1


@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
def test_the_publish_check_equals_the_reference(estimator):
    """The kernels' last check before publishing (algebra.publishable) against the reference's _publishable: an
    indefinite covariance repaired to the same matrix and counted once, a positive definite one kept as it is, a
    non-finite mean refused with the same message."""
    from rukf_ros.estimation.linalg import NonFiniteEstimate
    ref, _ = pair(estimator)
    reference_variance = ref.filter._reference_variance
    rng = np.random.default_rng(5)
    root = rng.standard_normal((5, 5))
    for matrix in (root @ root.T - 2.0 * np.eye(5), root @ root.T + np.eye(5)):
        matrix = 0.5 * (matrix + matrix.T)
        before = ref.filter.repair_count
        expected = ref.filter._publishable(np.zeros(5), matrix.copy())
        counted = ref.filter.repair_count - before
        work = matrix.copy()
        counter = np.zeros(1, dtype=np.int64)
        assert algebra.publishable(np.zeros(5), work, reference_variance, counter) == algebra.OK
        assert counter[0] == counted == (1 if np.linalg.eigvalsh(matrix)[0] <= 0 else 0)
        np.testing.assert_allclose(work, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
    counter = np.zeros(1, dtype=np.int64)
    assert algebra.publishable(np.array([0.0, math.inf, 0, 0, 0]), np.eye(5), 1.0, counter) == algebra.MEAN_NOT_FINITE
    with pytest.raises(NonFiniteEstimate, match='the updated mean is not finite'):
        ref.filter._publishable(np.array([0.0, math.inf, 0, 0, 0]), np.eye(5))
    assert issubclass(NonFiniteEstimate, ValueError)


def test_the_set_up_leaves_nothing_to_compile():
    """scripts/bootstrap.sh compiled the kernels into numba's cache: a new process loads them and compiles nothing
    (python -m rukf_ros.motor_estimator.compiled prints a line only when it had to compile)."""
    done = subprocess.run([sys.executable, '-m', 'rukf_ros.motor_estimator.compiled'], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert 'compiled the estimation kernels' not in done.stderr, \
        f'the cache was cold: the first node start would compile ({done.stderr.strip()})'


def test_the_estimator_node_says_when_it_had_to_compile(ros_context, monkeypatch):
    """A node that must compile the kernels logs one line saying so and how long it took; loading them from the
    cache says nothing."""
    from ros_helpers import overrides

    from rukf_ros.nodes import rukf_estimator
    lines = []
    for compiled_count in (3, 0):
        monkeypatch.setattr(compiled, 'warm_up_report',
                            lambda estimators, count=compiled_count: compiled.WarmUp(42.0, count, 3 - count))
        node = rukf_estimator.EstimatorNode(context=ros_context, parameter_overrides=overrides())
        monkeypatch.setattr(type(node.get_logger()), 'info', lambda self, message, **kw: lines.append(message),
                            raising=False)
        node._prepare_backend()
        node.destroy_node()
    assert lines == ['compiled the estimation kernels in 42.0 s (first run; cached from now on)']
