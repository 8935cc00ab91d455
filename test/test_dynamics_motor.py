"""MotorPlant, MotorProcessModel, friction and encoder: fast paths proven equal to the general Filippov
field, stick/breakaway physics, sub-stepping, noise model and bad input."""
import math
import re

import numpy as np
import pytest
from scipy.linalg import expm

from rukf_ros.dynamics import (
    Encoder,
    MotorParameters,
    MotorPlant,
    MotorProcessModel,
    StribeckFriction,
    friction_torque,
    integrate_fixed_step,
    motor_filippov_system,
    stribeck_basis,
)

PARAMS = MotorParameters()
STATIC = sum(PARAMS.alpha[:2])


# -- friction -----------------------------------------------------------------------------------------
def test_friction_torque_is_eq29_and_basis_is_eq30():
    omega = np.array([-3.0, -0.1, 0.0, 1e-3, 2.4, 10.0])
    a0, a1, a2 = 0.3, 0.2, 0.02
    expected = [(a0 + a1 * math.exp(-(w / 2.4) ** 2)) * np.sign(w) + a2 * w for w in omega]
    np.testing.assert_allclose(friction_torque(omega, [a0, a1, a2], 2.4), expected, rtol=1e-15)
    np.testing.assert_allclose(np.array([a0, a1, a2]) @ stribeck_basis(omega, 2.4), expected, rtol=1e-15)
    np.testing.assert_allclose(StribeckFriction().torque(omega), expected, rtol=1e-15)
    alphas = np.array([[0.3, 0.1], [0.2, 0.0], [0.02, 0.5]])
    np.testing.assert_allclose(friction_torque([1.0, -1.0], alphas, 2.4),
                               [friction_torque(1.0, alphas[:, 0], 2.4), friction_torque(-1.0, alphas[:, 1], 2.4)])
    assert StribeckFriction().static_friction == pytest.approx(0.5)
    with pytest.raises(ValueError, match='omega_s'):
        stribeck_basis(1.0, 0.0)
    with pytest.raises(ValueError, match='alpha must have shape'):
        friction_torque(1.0, [0.1, 0.2], 2.4)


# -- encoder ------------------------------------------------------------------------------------------
def test_encoder_quantises_to_nearest_count_with_uniform_error():
    encoder = Encoder(4096)
    assert encoder.resolution == pytest.approx(2 * math.pi / 4096)
    theta = np.random.default_rng(3).uniform(-20.0, 20.0, 200000)
    error = encoder.measure(theta) - theta
    assert np.abs(error).max() <= encoder.resolution / 2 * (1 + 1e-9)
    assert np.var(error) == pytest.approx(encoder.noise_variance, rel=0.02)
    assert abs(np.mean(error)) < 0.01 * encoder.resolution
    assert encoder.counts(encoder.resolution * 7.2) == 7
    assert encoder.measure(-encoder.resolution * 2.6) == pytest.approx(-3 * encoder.resolution)
    assert isinstance(encoder.measure(0.1), float)
    with pytest.raises(ValueError, match=re.escape('counts_per_rev: must be >= 1 and <= 1073741824 (got 0)')):
        Encoder(0)
    with pytest.raises(ValueError, match='theta must be finite'):
        encoder.measure(np.nan)


# -- plant --------------------------------------------------------------------------------------------
def test_plant_fast_path_equals_general_filippov_integration():
    """Ten substeps per 1 ms sample, torque held: the plant equals Euler on the general field."""
    plant = MotorPlant(PARAMS, substep=1e-4)
    system = motor_filippov_system(PARAMS, dt=1e-4)
    samples = 600
    torques = 0.9 * np.sin(2 * np.pi * 3.0 * 1e-3 * np.arange(samples))   # stick, slip both ways
    x = np.zeros(2)
    stuck_steps = 0
    for u in torques:
        fast = plant.advance(u, 1e-3)
        _, traj = integrate_fixed_step(system, x, 0.0, 1e-4, 10, u=u)
        x = traj[-1]
        np.testing.assert_allclose(fast, x, rtol=0, atol=1e-10)
        stuck_steps += fast[1] == 0.0
        x = fast                                                 # compare step by step from the same state
    assert stuck_steps > 20 and np.ptp(torques) > 1.5


def test_plant_sticks_below_breakaway_and_accelerates_above():
    plant = MotorPlant(PARAMS)
    for _ in range(200):
        plant.advance(0.49, 1e-3)
    assert plant.omega == 0.0 and plant.theta == 0.0
    assert plant.friction_torque() == pytest.approx(0.49)      # friction holds the motor
    plant.advance(0.6, 1e-3)
    # Just after breakaway: J dw/dt = u - (a0 + a1) to first order.
    assert plant.omega == pytest.approx(1e-3 * (0.6 - STATIC) / PARAMS.J, rel=1e-3)
    assert plant.friction_torque() == pytest.approx(PARAMS.friction.torque(plant.omega), rel=1e-12)
    assert plant.time == pytest.approx(0.201)
    plant.reset(theta=1.0, omega=-2.0)
    assert plant.state.tolist() == [1.0, -2.0] and plant.time == 0.0


def test_plant_slip_matches_closed_form_without_stribeck_or_viscous_terms():
    """Coulomb friction only: constant deceleration, omega(t) = w0 - (u... ) t exactly (Euler is exact)."""
    plant = MotorPlant(MotorParameters(alpha=(0.3, 0.0, 0.0)), substep=1e-4)
    plant.reset(omega=5.0)
    plant.advance(0.1, 0.25)                                     # (0.1 - 0.3)/0.01 = -20 rad/s^2
    assert plant.omega == pytest.approx(0.0, abs=1e-12)
    assert plant.theta == pytest.approx(5.0 * 0.25 - 0.5 * 20 * 0.25 ** 2, abs=5 * 1e-4 * 5.0)
    plant.advance(0.1, 1.0)                                      # then stuck: |u| < 0.3
    assert abs(plant.omega) < 1e-12


@pytest.mark.parametrize('J', [2e-6, 5e-7])
def test_a_light_rotor_reaches_its_steady_slip_instead_of_sticking_or_diverging(J):
    # 1 N m against Coulomb 0.3 + viscous 0.02 w: w -> 35 rad/s (the Stribeck term is gone there) with the
    # time constant J / alpha2 (0.1 ms, 25 us). With substeps of 0.1 ms the Filippov band (75 rad/s) swallowed
    # the slip (J 2e-6 stayed at 0) and Euler on the viscous term diverged (J 5e-7: -2.6e10 rad/s).
    plant = MotorPlant(MotorParameters(J=J), substep=1e-4)
    for _ in range(100):                                         # 0.1 s: a thousand time constants
        plant.advance(1.0, 1e-3)
    assert plant.omega == pytest.approx(35.0, rel=1e-3)
    assert plant.theta == pytest.approx(35.0 * 0.1, rel=1e-2)
    # and it stops again, stuck exactly, once the torque is below breakaway
    for _ in range(100):
        plant.advance(0.1, 1e-3)
    assert abs(plant.omega) < 1e-9


def test_the_substep_is_refined_only_where_the_band_would_swallow_the_motion():
    plant = MotorPlant(MotorParameters(), substep=1e-4)
    assert plant.substeps(1e-3, 50.0) == 10                     # the defaults, even at motor_sim's max_torque
    light = MotorPlant(MotorParameters(J=2e-6), substep=1e-4)
    steps = light.substeps(1e-3, 1.0)
    h = 1e-3 / steps
    assert h * (1.0 + 0.5) / 2e-6 <= 0.25 * 2.4 and steps <= 2 * 1e-3 * 1.5 / (2e-6 * 0.25 * 2.4)
    assert light.substeps(1e-3, 50.0) > 10 * steps


def test_plant_uneven_dt_is_split_into_equal_substeps():
    a, b = MotorPlant(PARAMS, substep=1e-4), MotorPlant(PARAMS, substep=1e-4)
    a.advance(0.8, 1.05e-3)                                      # 11 substeps of 0.954...e-4
    for _ in range(11):
        b.advance(0.8, 1.05e-3 / 11)
    np.testing.assert_allclose(a.state, b.state, rtol=1e-13)


@pytest.mark.parametrize('torque, dt, match', [(np.nan, 1e-3, 'torque'), (0.1, -1.0, 'dt'), (0.1, np.inf, 'dt')])
def test_plant_rejects_bad_input(torque, dt, match):
    with pytest.raises(ValueError, match=match):
        MotorPlant().advance(torque, dt)


@pytest.mark.parametrize('bad, message', [
    (dict(J=0.0), 'J: must be >= 1e-10 and <= 1000 (got 0.0)'),
    (dict(J=1e-12), 'J: must be >= 1e-10'),             # motor_sim's MIN_INERTIA; the plant took it
    (dict(J=2e3), 'J: must be >= 1e-10 and <= 1000'),
    (dict(J=True), 'J: expected a number, got True'),
    (dict(alpha=(0.3, -0.2, 0.0)), 'alpha: must be >= 0 and <= 1000 (got -0.2)'),
    (dict(alpha=(0.3, 0.2)), 'alpha: expected 3 values, got 2'),
    (dict(alpha=(2e3, 0.2, 0.0)), 'alpha: must be >= 0 and <= 1000 (got 2000.0)'),
    (dict(omega_s=-1.0), 'omega_s: must be > 0 and <= 1000 (got -1.0)'),
    (dict(omega_s=2e3), 'omega_s: must be > 0 and <= 1000'),
])
def test_parameters_are_validated_naming_the_field(bad, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        MotorParameters(**bad)


@pytest.mark.parametrize('make, message', [
    (lambda: MotorPlant(substep=0.0), 'substep: must be >= 1e-07 and <= 1 (got 0.0)'),
    (lambda: MotorPlant(substep=math.nan), 'substep: must be finite (got nan)'),
    (lambda: MotorPlant(substep=1e-9), 'substep: must be >= 1e-07 and <= 1 (got 1e-09)'),   # motor_sim's range
    (lambda: MotorPlant(substep=2.0), 'substep: must be >= 1e-07 and <= 1 (got 2.0)'),
    (lambda: Encoder(1 << 31), 'counts_per_rev: must be >= 1 and <= 1073741824 (got 2147483648)'),
    (lambda: Encoder(4096.5), 'counts_per_rev: expected an integer, got 4096.5'),
    (lambda: Encoder(True), 'counts_per_rev: expected a number, got True'),
])
def test_the_plant_and_the_encoder_refuse_what_their_declarations_do(make, message):
    # MotorPlant's substep and Encoder's counts_per_rev are declared beside them (motor_sim's parameters of the
    # names): one range, checked by the class, refused naming the parameter.
    with pytest.raises(ValueError, match=re.escape(message)):
        make()


def test_parameters_are_kept_as_plain_floats():
    params = MotorParameters(J=1, alpha=np.array([0.3, 0.2, 0.02]))
    assert params.alpha == (0.3, 0.2, 0.02) and type(params.alpha[0]) is float and type(params.J) is float


# -- process model ------------------------------------------------------------------------------------
def sigma_like_columns(rng, m, layout='theta_omega_alpha'):
    """Columns stuck, slipping, in the band, with negative friction and with s = 0 exactly."""
    omega = np.concatenate([rng.normal(0, 1e-4, m // 3), rng.normal(0, 2.0, m - m // 3)])
    alpha = np.array([0.3, 0.2, 0.02])[:, None] + rng.normal(0, [[0.2], [0.2], [0.02]], (3, m))
    alpha[:, 0] = [0.25, -0.25, 0.01]                           # s(0) = 0: singular
    alpha[:, 1] = [-0.3, -0.1, 0.02]                            # negative friction
    omega[:2] = 0.0
    rows = [omega, *alpha]
    if layout == 'theta_omega_alpha':
        rows.insert(0, rng.normal(0, 3.0, m))
    return np.vstack(rows)


@pytest.mark.parametrize('layout', ['theta_omega_alpha', 'omega_alpha'])
@pytest.mark.parametrize('omega_s', [2.4, 0.01])
def test_process_model_fast_path_equals_general_filippov_field(layout, omega_s):
    model = MotorProcessModel(omega_s=omega_s, layout=layout)
    system = model.filippov_system()
    rng = np.random.default_rng(11)
    X = sigma_like_columns(rng, 41, layout)
    sliding_seen = 0
    for u in (0.0, 0.2, -0.45, 0.7, -1.5):
        fast = model(X, u)
        ev = system.evaluate(X, 0.0, u)
        general = X + model.dt * ev.field
        np.testing.assert_allclose(fast, general, rtol=1e-12, atol=1e-14)
        assert np.all(np.isfinite(fast))
        sliding_seen += ev.sliding.sum()
    assert sliding_seen > 10


def test_process_model_long_dt_is_substepped_and_equals_repeated_steps():
    model = MotorProcessModel(max_substep=1e-3)
    X = sigma_like_columns(np.random.default_rng(5), 11)
    long = model(X, (0.3, 0.25))                                 # a 250 ms gap: 250 substeps at once
    short = X
    for _ in range(250):
        short = model(short, (0.3, 1e-3))
    np.testing.assert_allclose(long, short, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(model(X, (0.3, 0.0)), X)
    np.testing.assert_array_equal(long[2:], X[2:])               # parameters are random walks
    # Array torque, one per column, equals per-column scalar calls.
    torques = np.linspace(-1.0, 1.0, X.shape[1])
    np.testing.assert_array_equal(model(X, torques),
                                  np.column_stack([model(X[:, j:j + 1], float(torques[j]))[:, 0]
                                                   for j in range(X.shape[1])]))


def test_process_model_vectorised_equals_column_by_column_bit_for_bit():
    model = MotorProcessModel()
    X = sigma_like_columns(np.random.default_rng(9), 41)
    for u in (0.25, (-0.8, 2.5e-3)):
        columns = np.column_stack([model(X[:, j:j + 1], u)[:, 0] for j in range(X.shape[1])])
        assert np.array_equal(model(X, u), columns)


def test_stuck_sigma_points_stay_on_the_surface_without_angle_drift():
    model = MotorProcessModel()
    X = np.array([[1.0, -2.0], [0.0, 3e-5], [0.3, 0.35], [0.2, 0.1], [0.02, 0.0]])
    for _ in range(1000):
        X = model(X, 0.4)
    assert np.abs(X[1]).max() < 1e-15
    assert X[0, 0] == 1.0 and abs(X[0, 1] + 2.0) < 1e-7         # second one moved one step of 3e-5 * 1e-3


def test_process_noise_is_the_integrated_continuous_white_noise():
    model = MotorProcessModel(q_theta=1e-6, q_omega=0.5, q_alpha=(1e-3, 2e-3, 3e-5))
    dt = 0.01
    Q = model.process_noise(dt)
    # Van Loan: for dx = A x dt + dW with A = [[0, 1], [0, 0]], Qc = diag(q_theta, q_omega).
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    Qc = np.diag([1e-6, 0.5])
    M = expm(np.block([[-A, Qc], [np.zeros((2, 2)), A.T]]) * dt)
    Phi = M[2:, 2:].T
    np.testing.assert_allclose(Q[:2, :2], Phi @ M[:2, 2:], rtol=1e-12)
    np.testing.assert_allclose(Q[2:, 2:], np.diag([1e-3, 2e-3, 3e-5]) * dt, rtol=1e-15)
    assert np.all(np.linalg.eigvalsh(Q) > 0)
    assert model.process_noise().shape == (5, 5)
    paper = MotorProcessModel(layout='omega_alpha', q_omega=0.5)
    assert paper.process_noise(dt)[0, 0] == pytest.approx(0.5 * dt)
    assert paper.state_names == ('omega', 'alpha0', 'alpha1', 'alpha2') and paper.n == 4


def test_measurement_is_angle_or_omega():
    X = np.arange(10.0).reshape(5, 2)
    np.testing.assert_array_equal(MotorProcessModel().measure(X), X[:1])
    np.testing.assert_array_equal(MotorProcessModel(layout='omega_alpha').measure(X[:4]), X[:1])


@pytest.mark.parametrize('layout, n', [('theta_omega_alpha', 5), ('omega_alpha', 4)])
def test_measurement_matrix_is_the_measurement(layout, n):
    X = np.random.default_rng(3).normal(size=(n, 7))
    model = MotorProcessModel(layout=layout)
    assert model.measurement_matrix.shape == (1, n)
    np.testing.assert_array_equal(model.measurement_matrix @ X, model.measure(X))


def test_friction_of_columns_uses_each_columns_alpha():
    model = MotorProcessModel(omega_s=0.01)
    X = sigma_like_columns(np.random.default_rng(1), 7)
    expected = [friction_torque(X[1, j], X[2:, j], 0.01) for j in range(7)]
    np.testing.assert_allclose(model.friction(X), expected, rtol=1e-15)


@pytest.mark.parametrize('X, u, match', [
    (np.zeros((4, 3)), 0.1, r'shape \(5, m\)'),
    (np.full((5, 2), np.nan), 0.1, 'NaN/Inf'),
    (np.zeros((5, 2)), np.nan, 'torque must be finite'),
    (np.zeros((5, 2)), None, 'torque'),
    (np.zeros((5, 2)), (0.1, -1e-3), 'dt in u'),
    (np.zeros((5, 2)), (0.1, 1e-3, 3), 'tuple of length 3'),
])
def test_process_model_rejects_bad_input(X, u, match):
    with pytest.raises(ValueError, match=match):
        MotorProcessModel()(X, u)


def test_process_model_constructor_is_validated():
    with pytest.raises(ValueError, match='layout'):
        MotorProcessModel(layout='alpha_only')
    with pytest.raises(ValueError, match='omega_s'):
        MotorProcessModel(omega_s=0.0)
    with pytest.raises(ValueError, match='q_alpha'):
        MotorProcessModel(q_alpha=(-1.0, 0.0, 0.0))


# The motor's constants are written once (rukf_ros/dynamics/motor_constants.py); everything else refers to MOTOR.
_MOTOR_NAMES = {'J', 'omega_s', 'true_omega_s', 'counts_per_rev', 'true_alpha', 'TRUE_ALPHA', 'UNBIASED',
                'UNBIASED_OMEGA_S'}


def _typed_out_motor_constants(source: str):
    """Lines of ``source`` that type the motor's J, omega_s, counts_per_rev or alpha out as numbers: a literal
    (0.3, 0.2, 0.02), or a number given to (or as the default of) one of the motor's names,
    as an argument, keyword, annotated field or parameter declaration ``('J', 0.01, ...)``."""
    import ast
    found = set()
    motor_alpha = (0.3, 0.2, 0.02)

    def number(node):
        return isinstance(node, ast.Constant) and type(node.value) in (int, float)

    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Tuple, ast.List)) and len(node.elts) == 3 and all(map(number, node.elts)) \
                and tuple(e.value for e in node.elts) == motor_alpha:
            found.add(node.lineno)
        elif isinstance(node, ast.keyword) and node.arg in _MOTOR_NAMES and number(node.value):
            found.add(node.lineno)
        elif isinstance(node, (ast.AnnAssign, ast.Assign)):
            targets = [node.target] if isinstance(node, ast.AnnAssign) else node.targets
            if any(isinstance(t, ast.Name) and t.id in _MOTOR_NAMES for t in targets) and node.value is not None:
                value = node.value
                if isinstance(value, ast.Call) and value.args:        # J: float = setting(0.01, ...)
                    value = value.args[0]
                if number(value):
                    found.add(node.lineno)
        elif isinstance(node, ast.arguments):
            named = node.args[len(node.args) - len(node.defaults):] + node.kwonlyargs
            defaults = list(node.defaults) + list(node.kw_defaults)
            for arg, default in zip(named, defaults):
                if arg.arg in _MOTOR_NAMES and default is not None and number(default):
                    found.add(default.lineno)
        elif isinstance(node, ast.Call) and len(node.args) >= 2 and isinstance(node.args[0], ast.Constant) \
                and node.args[0].value in _MOTOR_NAMES and number(node.args[1]):
            found.add(node.lineno)                                   # ParameterSpec('J', 0.01, ...)
    return sorted(found)


def test_the_motor_constants_are_written_once():
    from pathlib import Path
    package = Path(__file__).resolve().parents[1] / 'rukf_ros'
    offenders = []
    for path in sorted(package.rglob('*.py')):
        if path.name == 'motor_constants.py' or path.parts[-3:-1] == ('rukf_ros', 'bag'):
            continue      # the bag layer may not import dynamics: its synthetic test bag states its own numbers
        offenders += [f'{path.relative_to(package.parent)}:{line}'
                      for line in _typed_out_motor_constants(path.read_text(encoding='utf-8'))]
    assert not offenders, 'the motor constants typed out again (use rukf_ros.dynamics.MOTOR): ' + ', '.join(offenders)


def test_the_constant_finder_finds_what_it_is_for():
    assert _typed_out_motor_constants('x = (0.3, 0.2, 0.02)\nf(J=0.01)\ndef g(omega_s=2.4): pass\n'
                                      "P('counts_per_rev', 4096)\nclass C:\n    J: float = setting(0.01, 'J')\n"
                                      "y = MOTOR.J\nz = f(J=MOTOR.J)\n") == [1, 2, 3, 4, 6]
