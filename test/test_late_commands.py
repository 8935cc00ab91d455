"""Late torque commands (half of them 1-3 samples late, as from a busy controller): told the torque the drive
applied (the effort field of the encoder message), the estimator converges and the loop tracks; pairing each
sample with the command stamped before it (which a late command makes wrong) tracks measurably worse on the
same plant, disturbance and delays. Also the input rules' handling of a reported torque."""
import math

import numpy as np
import pytest

from rukf_ros.dynamics.motor import MotorParameters
from rukf_ros.experiment.late_commands import TRUE_ALPHA, run_late_commands
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.input_rules import InputRules


@pytest.fixture(scope='module')
def late_runs():
    return {source: run_late_commands(source, duration=20.0, late_probability=0.5, max_delay=3, seed=1)
            for source in ('effort', 'command')}


def test_with_the_applied_torque_the_estimate_converges_and_the_loop_tracks(late_runs):
    effort = late_runs['effort']
    assert 0.4 < effort.late_fraction < 0.6
    assert effort.alpha_error < 0.15, effort.alpha_final           # within 15 % of the truth after 20 s
    assert effort.tracking_rms < 1e-3                               # < 1 mrad; the reference spans +-2.8 rad
    assert effort.max_abs_angle < 3.0


def test_pairing_with_commands_that_were_not_applied_tracks_worse(late_runs):
    assert late_runs['command'].tracking_rms > 1.2 * late_runs['effort'].tracking_rms


def test_on_time_commands_make_both_sources_identical():
    on_time = [run_late_commands(source, duration=2.0, late_probability=0.0) for source in ('effort', 'command')]
    assert on_time[0] == on_time[1]


def _rules():
    return InputRules(FrictionEstimator(FrictionEstimatorConfig(estimator='ukf')))


def test_a_reported_torque_is_used_without_pairing_or_waiting():
    rules = _rules()
    rules.sample(0, 0.0, applied=0.0)
    out = rules.sample(1_000_000, 0.0, applied=0.4)
    assert out and rules.torque_unmatched == 0
    paired = _rules()
    paired.sample(0, 0.0)
    paired.torque(0, 0.4)
    again = paired.sample(1_000_000, 0.0)
    np.testing.assert_array_equal(out[-1].values, again[-1].values)   # same torque, same estimate


@pytest.mark.parametrize('applied, reason', [(math.nan, 'non_finite'), (1e9, 'implausible_value')])
def test_a_bad_reported_torque_drops_the_sample(applied, reason):
    rules = _rules()
    assert rules.sample(0, 0.0, applied=applied) == []
    assert rules.dropped[reason] == 1


def test_the_simulated_truth_is_the_motor_the_nodes_simulate():
    assert TRUE_ALPHA == tuple(MotorParameters().alpha)
