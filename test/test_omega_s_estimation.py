"""The Stribeck velocity as an estimated parameter (FrictionEstimatorConfig.estimate_omega_s): the estimate moves
from the biased 0.01 toward the plant's 2.4 in a short closed loop; with its prior and random walk shrunk to nothing
the 6-state estimator is the 5-state one holding omega_s; bad settings are refused naming the field."""
import json
import math

import numpy as np
import pytest

from rukf_ros.control.reference import PaperReference
from rukf_ros.experiment.cli import make_config
from rukf_ros.experiment.closed_loop import run_closed_loop
from rukf_ros.motor_estimator.friction_estimator import ESTIMATE_COLUMNS, FrictionEstimator, FrictionEstimatorConfig

TRUE_OMEGA_S = 2.4
BIASED_OMEGA_S = 0.01


@pytest.mark.parametrize('estimator', ['ukf', 'irukf'])
def test_estimate_moves_from_the_biased_start_toward_the_truth(estimator):
    # 6 s with a faster envelope (0.1 Hz instead of 0.01) so that the velocity sweeps through and beyond the
    # Stribeck range within the run; seed 0, deterministic. The prior std of log omega_s is 1.5 here (2.4 at
    # 3.7 std): with the default 2.75 the sigma points span a factor ~800 either way and short runs like this
    # one can collapse toward omega_s ~ 0 first, where omega_s no longer shows in the data (seen in 2 of 5
    # seeds of this run with the UKF) -- what the multi-seed study has to settle.
    config = make_config(estimator, omega_s=BIASED_OMEGA_S, duration=6.0, seed=0, estimate_omega_s=True)
    config = config.replace(reference=PaperReference(envelope_hz=0.1),
                            estimator=config.estimator.replace(log_omega_s_std=1.5))
    trace = run_closed_loop(config)
    omega_s_hat = trace['omega_s_hat']
    final = float(omega_s_hat[-1])
    start_error = abs(math.log(BIASED_OMEGA_S / TRUE_OMEGA_S))      # 5.5 (a factor 240)
    final_error = abs(math.log(final / TRUE_OMEGA_S))
    print(f'{estimator}: omega_s_hat {BIASED_OMEGA_S} -> {final:.4g} after 6 s (truth {TRUE_OMEGA_S}); '
          f'log error {start_error:.2f} -> {final_error:.2f}; std {trace["omega_s_std"][-1]:.3g}')
    assert final > 0.1
    assert final_error < 0.5 * start_error
    assert np.all(np.isfinite(omega_s_hat)) and np.all(trace['omega_s_std'] > 0)


def _recorded_data(seconds=1.5):
    """Encoder angles and torques of a short closed loop (5-state estimator), replayed open loop below."""
    config = make_config('ukf', omega_s=TRUE_OMEGA_S, duration=seconds, seed=1)
    trace = run_closed_loop(config.replace(reference=PaperReference(envelope_hz=0.2)))
    torque_before = np.concatenate([[0.0], trace['torque'][:-1]])   # the torque applied since the previous sample
    return trace['t'], trace['angle_measured'], torque_before


@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
def test_held_omega_s_gives_the_five_state_estimator(estimator):
    stamps, angles, torques = _recorded_data()
    # (estimate_omega_s keeps the alphas >= 0: the five-state one is constrained alike.)
    fixed = FrictionEstimatorConfig(estimator=estimator, omega_s=TRUE_OMEGA_S, constrain_alpha=True)
    # Scaled sigma points spread sqrt(alpha^2 (n + kappa)) per axis: the same spread for n = 6 and n = 5 needs
    # kappa one larger for 5 states; the 6-state set's two points along log omega_s (a 1e-9 spread: they are
    # the mean to first order) then carry exactly the 5-state centre point's extra weight.
    held = fixed.replace(estimate_omega_s=True, log_omega_s_std=1e-9, log_omega_s_noise_density=0.0,
                         sigma_kappa=fixed.sigma_kappa - 1.0)
    five = FrictionEstimator(fixed).run(stamps, angles, torques)
    six_estimator = FrictionEstimator(held)
    six = six_estimator.run(stamps, angles, torques)
    assert six.shape == five.shape == (len(stamps), len(ESTIMATE_COLUMNS))
    difference = np.max(np.abs(six - five))
    print(f'{estimator}: max |6-state - 5-state| over {len(stamps)} samples x 12 columns = {difference:.2e}')
    assert difference < 1e-9
    value, std = six_estimator.omega_s_estimate()
    assert abs(value - TRUE_OMEGA_S) < 1e-9 and std < 1e-8
    # and the process models themselves: the 6-state F at log omega_s = log 2.4 is the 5-state F
    est5 = FrictionEstimator(fixed)
    X = np.random.default_rng(3).normal(size=(5, 40)) * np.array([[1.0], [3.0], [0.3], [0.2], [0.02]])
    X6 = np.vstack([X, np.full((1, 40), math.log(TRUE_OMEGA_S))])
    for u in ((0.4, 1e-3), (-1.0, 7e-3)):
        np.testing.assert_allclose(six_estimator.process_model(X6, u)[:5], est5.process_model(X, u),
                                   rtol=1e-13, atol=1e-13)


def test_fixed_omega_s_estimates_report_the_setting():
    est = FrictionEstimator(FrictionEstimatorConfig(omega_s=0.01))
    e = est.step(0.0, 0.0, 0.0)
    assert (e.omega_s, e.omega_s_std) == (0.01, 0.0) == est.omega_s_estimate()
    assert est.filter.mean.shape == (5,)


def test_the_estimate_reports_the_estimated_omega_s_and_its_std():
    config = FrictionEstimatorConfig(estimate_omega_s=True, omega_s=0.5, log_omega_s_std=0.3)
    est = FrictionEstimator(config)
    assert est.filter.mean.shape == (6,)
    value, std = est.omega_s_estimate()
    assert value == pytest.approx(0.5, rel=1e-15) and std == pytest.approx(0.5 * 0.3, rel=1e-15)
    e = est.step(0.0, 1e-4, 0.1)
    log_mean, log_var = est.filter.mean[5], est.filter.cov[5, 5]
    assert e.omega_s == pytest.approx(math.exp(log_mean), rel=1e-15)
    assert e.omega_s_std == pytest.approx(math.exp(log_mean) * math.sqrt(log_var), rel=1e-15)


def test_retune_keeps_the_six_state_and_reset_takes_five_states():
    config = FrictionEstimatorConfig(estimate_omega_s=True, omega_s=0.01)
    est = FrictionEstimator(config)
    for k in range(30):
        est.step(k * 1e-3, 1e-3 * k, 0.5)
    mean, cov = est.filter.mean.copy(), est.filter.cov.copy()
    est.retune(config.replace(log_omega_s_noise_density=1e-2, velocity_noise_density=2e-2))
    np.testing.assert_array_equal(est.filter.mean, mean)
    np.testing.assert_array_equal(est.filter.cov, cov)
    assert est.process_model.estimates_omega_s
    with pytest.raises(ValueError, match='estimate_omega_s'):
        est.retune(est.config.replace(estimate_omega_s=False))
    # a re-initialisation from the data gives 5 states: the configured log omega_s prior is appended
    est.reset(x0=np.array([0.1, 0.2, 0.3, 0.2, 0.02]), P0=np.diag([1e-4, 1e-2, 0.09, 0.04, 4e-4]))
    assert est.filter.mean[5] == pytest.approx(math.log(0.01))
    assert est.filter.cov[5, 5] == pytest.approx(config.log_omega_s_std ** 2)
    assert np.all(est.filter.cov[5, :5] == 0.0)


@pytest.mark.parametrize('field, value', [
    ('estimate_omega_s', 'yes'), ('estimate_omega_s', 1), ('estimate_omega_s', None),
    ('log_omega_s_std', 0.0), ('log_omega_s_std', -1.0), ('log_omega_s_std', math.nan),
    ('log_omega_s_std', math.inf), ('log_omega_s_std', True),
    ('log_omega_s_noise_density', -1e-3), ('log_omega_s_noise_density', math.nan),
    ('log_omega_s_noise_density', '1e-3'),
])
def test_bad_settings_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        FrictionEstimatorConfig(**{field: value})
    with pytest.raises(ValueError, match=field):
        FrictionEstimatorConfig.from_mapping({field: value, 'estimate_omega_s': True} if field != 'estimate_omega_s'
                                             else {field: value})


def test_fixed_runs_record_the_setting_in_the_trace():
    trace = run_closed_loop(make_config('ukf', omega_s=0.01, duration=0.2))
    assert np.all(trace['omega_s_hat'] == 0.01) and np.all(trace['omega_s_std'] == 0.0)
    assert trace.meta['label'] == 'ukf_ws0.01_seed0'
    estimated = make_config('ukf', omega_s=0.01, duration=0.2, estimate_omega_s=True)
    assert run_closed_loop(estimated).meta['label'] == 'ukf_ws0.01_est_seed0'


def test_the_experiment_cli_runs_with_omega_s_estimated(tmp_path):
    from rukf_ros.experiment.cli import main
    assert main(['run', '--estimator', 'ukf', '--omega-s', '0.01', '--estimate-omega-s', '--duration', '0.5',
                 '--output', str(tmp_path), '--no-progress']) == 0
    columns = dict(np.load(tmp_path / 'ukf_ws0.01_est_seed0.npz'))
    meta = json.loads((tmp_path / 'ukf_ws0.01_est_seed0.json').read_text())
    assert meta['config']['estimator']['estimate_omega_s'] is True
    assert columns['omega_s_hat'].shape == (500,) and columns['omega_s_hat'][0] != 0.01   # it is estimated
    assert np.all(columns['omega_s_std'] > 0)


# ---- omega_s bounds, and omega_s estimated together with constrain_alpha -----------------------------------------

@pytest.mark.parametrize('estimator', ['ukf', 'rukf', 'irukf'])
def test_constrain_alpha_works_with_omega_s_estimated(estimator):
    # Before the bounds knew of the sixth state this configuration could not be built (bounds of dimension 5
    # for a 6-state filter): a ValueError at start-up.
    config = FrictionEstimatorConfig(estimator=estimator, estimate_omega_s=True, omega_s=BIASED_OMEGA_S,
                                     constrain_alpha=True)
    bounds = FrictionEstimator(config).filter.bounds
    np.testing.assert_array_equal(bounds.lower, [-np.inf, -np.inf, 0.0, 0.0, 0.0, math.log(config.omega_s_min)])
    np.testing.assert_array_equal(bounds.upper, [np.inf] * 5 + [math.log(config.omega_s_max)])


def _omega_s_track(estimator, stamps, angles, torques):
    return [estimator.step(t, angle, torque).omega_s for t, angle, torque in zip(stamps, angles, torques)]


@pytest.mark.parametrize('estimator', ['ukf', 'irukf'])
def test_the_omega_s_estimate_stays_within_its_bounds(estimator):
    # A narrow band around the biased start and data from the true 2.4: the unbounded estimate leaves the band
    # (it moves toward 2.4, the test above), the bounded one is held at omega_s_max, never beyond, and the other
    # states stay finite.
    stamps, angles, torques = _recorded_data(seconds=1.5)
    bounded = FrictionEstimatorConfig(estimator=estimator, estimate_omega_s=True, omega_s=0.5, log_omega_s_std=1.0,
                                      omega_s_min=0.2, omega_s_max=0.6)
    free = bounded.replace(omega_s_min=1e-3, omega_s_max=1e2)
    omega_free, omega_bounded = (_omega_s_track(FrictionEstimator(c), stamps, angles, torques) for c in (free, bounded))
    print(f'{estimator}: omega_s_hat max free {max(omega_free):.4g}, bounded {max(omega_bounded):.4g}')
    assert max(omega_free) > 0.6 * 1.05                           # the bound matters in this run
    assert min(omega_bounded) >= 0.2 * (1 - 1e-12) and max(omega_bounded) <= 0.6 * (1 + 1e-12)
    assert max(omega_bounded) > 0.59                              # held at the bound, not short of it


@pytest.mark.parametrize('settings, message', [
    (dict(omega_s_min=0.0), 'omega_s_min'), (dict(omega_s_max=-1.0), 'omega_s_max'),
    (dict(omega_s_min=math.nan), 'omega_s_min'), (dict(omega_s_min=5.0, omega_s_max=1.0), 'omega_s_min'),
    (dict(estimate_omega_s=True, omega_s=200.0), r'omega_s \(the initial estimate'),
    (dict(estimate_omega_s=True, omega_s=0.01, omega_s_min=0.1), r'omega_s \(the initial estimate'),
])
def test_bad_omega_s_bounds_are_refused_naming_them(settings, message):
    with pytest.raises(ValueError, match=message):
        FrictionEstimatorConfig(**settings)


# ---- the bounds are not a trap (issue 23 item 6, issue 24 item 4) -------------------------------------------------

def _held_at_a_bound(omega_s_hat, config, factor=1.5):
    return bool(np.all(omega_s_hat <= factor * config.omega_s_min)
                or np.all(omega_s_hat >= config.omega_s_max / factor))


@pytest.mark.parametrize('seed', [1, 5])
def test_the_ukf_from_the_biased_start_is_not_held_at_the_lower_bound(seed):
    # Seeds 1 and 5 of the paper's task are two where the UKF, started at the biased 0.01, drove alpha1 to about
    # -0.7 within a second and omega_s to its 1e-3 bound, where it stayed (0.0011-0.0013 over the last 10 s of
    # 40 s before log_omega_s_memory; 20 s at the bound gave its log std 0.04-0.06, the data nothing). With the
    # memory the variance returns to the prior's once the data stop informing omega_s and the estimate leaves
    # the bound; with the variance alone alpha1 stayed < 0 and hid omega_s (0.037 and 0.0035 at 40 s); since the
    # mean is forgotten with the information alpha1 returns toward its prior and omega_s to 2.62 and 2.58 at 40 s.
    config = make_config('ukf', omega_s=BIASED_OMEGA_S, duration=40.0, seed=seed, estimate_omega_s=True)
    trace = run_closed_loop(config)
    last = trace['omega_s_hat'][trace['t'] >= 30.0]
    print(f'seed {seed}: omega_s_hat over the last 10 s {last.min():.4g} .. {last.max():.4g}')
    assert not _held_at_a_bound(last, config.estimator)


def test_the_ukf_gets_back_from_an_effort_glitch(monkeypatch):
    # Issue 23 item 6: 2 s of the effort reported x3 from t = 10 s (true omega_s 2.4, started there) drove the
    # UKF's alpha1 to -5..-3 N m and omega_s to 0.04 .. 0.001, where alpha1 is hidden from the data; the variance
    # floor alone gave both their prior's variance back but left the means there (omega_s 0.0126 at 40 s, alpha1
    # -3.0). The memory forgets the data's pull on the mean with their information: where the data say nothing
    # any more the means return toward the prior's, alpha1 becomes visible again and the data take omega_s back.
    import rukf_ros.experiment.closed_loop as closed_loop

    class Glitched(FrictionEstimator):
        def step(self, stamp, angle, torque):
            return super().step(stamp, angle, 3.0 * torque if 10.0 <= stamp < 12.0 else torque)

    monkeypatch.setattr(closed_loop, 'FrictionEstimator', Glitched)
    config = make_config('ukf', omega_s=TRUE_OMEGA_S, duration=40.0, seed=0, estimate_omega_s=True)
    trace = run_closed_loop(config)
    omega_s_hat, alpha1_hat = trace['omega_s_hat'][-1], trace['alpha1_hat'][-1]
    print(f'after the x3 glitch: omega_s_hat {trace["omega_s_hat"][trace["t"] >= 13.0].min():.3g} at least, '
          f'{omega_s_hat:.3g} at 40 s; alpha1_hat {alpha1_hat:.3g}')
    assert TRUE_OMEGA_S / 3 < omega_s_hat < 3 * TRUE_OMEGA_S
    assert 0.0 < alpha1_hat < 0.4
