"""Noise fitted to data (rukf_ros.motor_estimator.tuning, `rukf-bag tune`): the innovations' log-likelihood is
the formula's, a fit on a stream with known noise recovers it within the interval it prints, the same from a bag
through the CLI, whose parameter file the node and the estimator accept; bad input is refused in one line."""
import math

import numpy as np
import pytest
import yaml

from rukf_ros.bag import metadata as md
from rukf_ros.bag.types import JOINT_STATE
from rukf_ros.bag.writer import BagWriter
from rukf_ros.bag_tools.cli import main
from rukf_ros.bag_tools.estimator_run import load_estimator_config
from rukf_ros.bag_tools.tune import bag_stream
from rukf_ros.cdr import joint_state as jsc
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig
from rukf_ros.motor_estimator.tuning import NisConsistency, SampleStream, evaluate, fit_noise, simulate_stream

TRUE_Q, TRUE_R = 2e-2, 2e-7
#: The start, 10x off in both: the fit has to find its way. The alpha noise adaptation at its default (10 s): the
#: fit runs the filter with a fixed Q all the same (with the adaptation in the fit the interval of q_omega narrowed
#: to [0.0138, 0.0184] and missed the true 0.02).
START = FrictionEstimatorConfig(estimator='ukf', velocity_noise_density=2e-3, measurement_variance=2e-6)


@pytest.fixture(scope='module')
def stream():
    return simulate_stream(10.0, TRUE_Q, TRUE_R, config=START, seed=1)


def test_the_log_likelihood_is_the_innovation_formula():
    # One sample: the prediction of theta from the prior (0, std 0.01; omega std 0.1) over dt is 0 with
    # variance P_theta + dt^2 P_omega + Q_theta(dt); S adds R.
    config = FrictionEstimatorConfig(estimator='ukf', measurement_variance=3e-7)
    y, dt = 0.004, config.dt
    q_theta = config.angle_noise_density * dt + config.velocity_noise_density * dt ** 3 / 3
    S = 0.01 ** 2 + dt ** 2 * 0.1 ** 2 + q_theta + 3e-7
    result = evaluate(config, SampleStream([0.0], [y], [0.0]))
    assert result.log_likelihood == pytest.approx(-0.5 * (math.log(2 * math.pi * S) + y * y / S), rel=1e-9)
    assert result.nis[0] == pytest.approx(y * y / S, rel=1e-9) and result.used == 1


def test_nis_consistency_counts_the_chi2_band():
    nis = np.random.default_rng(0).chisquare(1, 200_000)
    consistency = NisConsistency.of(nis)
    assert consistency.mean == pytest.approx(1.0, abs=0.01) and consistency.outside == pytest.approx(0.05, abs=0.002)
    assert NisConsistency.of(4 * nis).outside > 0.2


def test_the_fit_recovers_the_noise_within_its_interval(stream):
    fit = fit_noise(stream, START, ('velocity_noise_density', 'measurement_variance'), skip=1000)
    for name, truth in (('velocity_noise_density', TRUE_Q), ('measurement_variance', TRUE_R)):
        low, high = fit.intervals[name]
        assert low < truth < high, (name, truth, fit.intervals[name])
        assert high / low < 3.0, fit.intervals[name]              # an interval that says something
        assert f'[{low:.4g}, {high:.4g}]' in fit.text()          # ... and is the one printed
    assert fit.log_likelihood > fit.log_likelihood_start
    assert abs(fit.nis.mean - 1.0) < 0.05 < abs(fit.nis_start.mean - 1.0)
    assert fit.config.velocity_noise_density == fit.values['velocity_noise_density']


def test_J_and_omega_s_from_a_near_start_and_a_start_too_far_is_noted():
    true = START.replace(velocity_noise_density=TRUE_Q, measurement_variance=TRUE_R)
    stream = simulate_stream(5.0, TRUE_Q, TRUE_R, config=true, seed=3)
    fit = fit_noise(stream, true.replace(J=0.0115, omega_s=1.2), ('J', 'omega_s'), skip=1000)
    for name, truth in (('J', true.J), ('omega_s', true.omega_s)):
        low, high = fit.intervals[name]
        assert low < truth < high, (name, fit.intervals[name])
    assert not fit.notes
    # With J twice the truth the filter loses the data (mean NIS ~1e6): the fit says so rather than pretending.
    lost = fit_noise(stream, true.replace(J=0.02), ('J',), skip=1000, max_evaluations=20)
    assert any('does not follow the data' in note for note in lost.notes)


def _write_bag(path, stream: SampleStream, with_torque=True):
    """A recording as the recorder writes one: encoder samples, and the command each sample's period used,
    stamped with the sample it followed."""
    qos = [md.qos_profile(depth=100)]
    with BagWriter(path) as writer:
        encoder = writer.add_topic('/motor/encoder', JOINT_STATE, qos)
        torque = writer.add_topic('/motor/torque_command', JOINT_STATE, qos) if with_torque else None
        count = len(stream)
        for k in range(count):
            t_ns = int(round(stream.stamps[k] * 1e9))
            writer.write(encoder, t_ns, jsc.encode(t_ns, ['motor_joint'], [float(stream.angles[k])]))
            if torque is not None and k + 1 < count:
                writer.write(torque, t_ns + 1, jsc.encode(t_ns, ['motor_joint'],
                                                          effort=[float(stream.torques[k + 1])]))


def test_tune_a_bag_from_the_command_line(stream, tmp_path, capsys):
    bag, params = tmp_path / 'run', tmp_path / 'tuned.yaml'
    _write_bag(bag, stream)
    read = bag_stream(bag, START)                      # the node's pairing gives back the simulated inputs
    np.testing.assert_array_equal(read.angles, stream.angles)
    np.testing.assert_array_equal(read.torques[1:], stream.torques[1:])
    assert main(['tune', str(bag), '-o', str(params), '--fit', 'velocity_noise_density', '--skip', '1',
                 '--config', str(_start_file(tmp_path))]) == 0
    out = capsys.readouterr().out
    assert 'velocity_noise_density' in out and '95 % interval' in out and 'mean NIS' in out and str(params) in out
    document = yaml.safe_load(params.read_text())
    values = document['rukf_estimator']['ros__parameters']
    assert set(values) == {'velocity_noise_density'}
    fitted = values['velocity_noise_density']
    low, high = (float(x) for x in out.split('velocity_noise_density')[-1].split('[')[1].split(']')[0].split(','))
    assert low < TRUE_Q < high and low < fitted < high
    # The file loads as estimator settings (on top of the node's defaults) ...
    config = load_estimator_config(params)
    assert config.velocity_noise_density == fitted
    # ... and every value is one the node's declared parameter accepts.
    from rukf_ros.nodes import rukf_estimator
    specs = {s.name: s for s in rukf_estimator.CONFIG_PARAMETERS}
    assert all(specs[name].check(value) is None for name, value in values.items())
    # A second call does not overwrite the file unless asked to.
    assert main(['tune', str(bag), '-o', str(params), '--fit', 'velocity_noise_density']) == 2
    assert 'exists already' in capsys.readouterr().err


def _start_file(folder):
    path = folder / 'start.yaml'
    path.write_text(yaml.safe_dump({'rukf_estimator': {'ros__parameters': {
        'estimator': 'ukf', 'velocity_noise_density': START.velocity_noise_density,
        'measurement_variance': TRUE_R}}}))       # R known: the CLI fits the velocity noise alone
    return path


def test_the_full_default_fit_writes_every_fitted_setting(stream):
    fit = fit_noise(SampleStream(stream.stamps[:3000], stream.angles[:3000], stream.torques[:3000]), START,
                    skip=500, max_evaluations=60)
    values = fit.parameters()
    assert set(values) == {'velocity_noise_density', 'alpha_noise_density', 'measurement_variance'}
    config = FrictionEstimatorConfig.from_mapping(values, estimator='ukf')
    assert config.alpha_noise_density == pytest.approx([fit.values['alpha_noise_scale'] * q
                                                        for q in START.alpha_noise_density])


@pytest.mark.parametrize('make,argv,needle', [
    (None, ['tune', '{tmp}/missing'], 'missing'),
    ('no_torque', ['tune', '{tmp}/bag'], '/motor/torque_command'),
    ('short', ['tune', '{tmp}/bag', '--skip', '0'], 'too few'),
    ('short', ['tune', '{tmp}/bag', '-o', '{tmp}/bag/inside.yaml'], 'inside the input bag'),
    (None, ['tune', '{tmp}/bag', '--fit', 'velocity_noise_density,gain'], '--fit'),
    (None, ['tune', '{tmp}/bag', '--skip', '-1'], '--skip'),
])
def test_bad_input_is_one_line_and_exit_2(make, argv, needle, tmp_path, capsys):
    short = simulate_stream(0.02, TRUE_Q, TRUE_R, config=START)
    if make:
        _write_bag(tmp_path / 'bag', short, with_torque=(make != 'no_torque'))
    argv = [a.replace('{tmp}', str(tmp_path)) for a in argv]
    try:
        code = main(argv)
    except SystemExit as exc:                    # argparse's usage errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert err.count('\n') == 1 and needle in err, err
    assert not list(tmp_path.glob('*.yaml'))
