"""PD + friction compensation law: hand-computed torques, saturation, compensation velocity, bad input."""
import math
import re

import numpy as np
import pytest

from rukf_ros.control.law import ControllerGains, FrictionCompensatingPD, stribeck_torque
from rukf_ros.dynamics.friction import friction_torque

ALPHA = np.array([0.3, 0.2, 0.02])


def test_stribeck_torque_matches_dynamics_friction():
    omegas = np.concatenate([np.linspace(-20, 20, 401), [0.0, 1e-9, -1e-9, 2.4, -2.4]])
    for omega_s in (2.4, 0.01):
        expected = friction_torque(omegas, ALPHA, omega_s)
        got = [stribeck_torque(w, *ALPHA, omega_s) for w in omegas]
        np.testing.assert_allclose(got, expected, rtol=1e-14, atol=1e-15)


def test_torque_by_hand():
    gains = ControllerGains(kp=30.0, kd=2.0, torque_limit=10.0)
    law = FrictionCompensatingPD(gains, J=0.01, omega_s=2.4)
    out = law.torque(theta_r=1.0, omega_r=3.0, alpha_r=50.0, theta_hat=0.9, omega_hat=2.5, alpha_hat=ALPHA)
    feedback = 30.0 * 0.1 + 2.0 * 0.5
    compensation = (0.3 + 0.2 * math.exp(-(2.5 / 2.4) ** 2)) + 0.02 * 2.5
    assert out.feedback == pytest.approx(feedback, rel=1e-12)
    assert out.feedforward == pytest.approx(0.5, rel=1e-12)
    assert out.compensation == pytest.approx(compensation, rel=1e-12)
    assert out.torque == pytest.approx(feedback + 0.5 + compensation, rel=1e-12)
    assert not out.saturated


def test_compensation_velocity_reference_and_switches():
    base = dict(kp=10.0, kd=1.0, torque_limit=10.0)
    args = dict(theta_r=0.0, omega_r=-1.0, alpha_r=0.0, theta_hat=0.0, omega_hat=1.0, alpha_hat=ALPHA)
    with_estimate = FrictionCompensatingPD(ControllerGains(**base), 0.01, 2.4).torque(**args)
    with_reference = FrictionCompensatingPD(ControllerGains(**base, compensation_velocity='reference'),
                                            0.01, 2.4).torque(**args)
    assert with_estimate.compensation == pytest.approx(stribeck_torque(1.0, *ALPHA, 2.4))
    assert with_reference.compensation == pytest.approx(stribeck_torque(-1.0, *ALPHA, 2.4))
    none = FrictionCompensatingPD(ControllerGains(**base, compensation=False, feedforward=False),
                                  0.01, 2.4).torque(**{**args, 'alpha_r': 100.0})
    assert none.compensation == 0.0 and none.feedforward == 0.0
    assert none.torque == pytest.approx(none.feedback)


def test_saturation_both_signs():
    law = FrictionCompensatingPD(ControllerGains(kp=100.0, kd=0.0, torque_limit=2.0), 0.01, 2.4)
    up = law.torque(1.0, 0.0, 0.0, 0.0, 0.0, ALPHA)
    down = law.torque(-1.0, 0.0, 0.0, 0.0, 0.0, ALPHA)
    assert (up.torque, up.saturated) == (2.0, True)
    assert (down.torque, down.saturated) == (-2.0, True)


@pytest.mark.parametrize('bad, message', [
    (dict(kp=-1), 'kp: must be >= 0 and <= 1e+06 (got -1)'),
    (dict(kp=2e6), 'kp: must be >= 0 and <= 1e+06 (got 2000000.0)'),   # the node's range; accepted before
    (dict(kd=float('nan')), 'kd: must be finite (got nan)'),
    (dict(kd=1e7), 'kd: must be >= 0 and <= 1e+06'),
    (dict(torque_limit=0.0), 'torque_limit: must be > 0 and <= 1e+06 (got 0.0)'),
    (dict(torque_limit=1e9), 'torque_limit: must be > 0 and <= 1e+06'),
    (dict(compensation_velocity='measured'),
     "compensation_velocity: must be one of estimate, reference (got 'measured')"),
    (dict(kp='10'), "kp: expected a number, got '10'"),
    (dict(compensation=1), 'compensation: expected a bool, got 1'),
    (dict(feedforward='yes'), "feedforward: expected a bool, got 'yes'"),
])
def test_bad_gains_are_refused_naming_the_field(bad, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        ControllerGains(**bad)


@pytest.mark.parametrize('J, omega_s, message', [
    (0.0, 2.4, 'J: must be >= 1e-10 and <= 1000 (got 0.0)'),
    (1e-200, 2.4, 'J: must be >= 1e-10'),          # the node's MIN_INERTIA; the law took it (J^2 underflows)
    (2e3, 2.4, 'J: must be >= 1e-10 and <= 1000'),
    (0.01, 0.0, 'omega_s: must be > 0 and <= 1000 (got 0.0)'),
    (0.01, 1e4, 'omega_s: must be > 0 and <= 1000'),
    (0.01, float('inf'), 'omega_s: must be finite'),
])
def test_a_bad_compensation_model_is_refused_naming_the_argument(J, omega_s, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        FrictionCompensatingPD(ControllerGains(), J, omega_s)


def test_bad_inputs():
    law = FrictionCompensatingPD(ControllerGains(), 0.01, 2.4)
    with pytest.raises(ValueError, match='finite'):
        law.torque(0.0, 0.0, 0.0, float('nan'), 0.0, ALPHA)
    with pytest.raises(ValueError, match='alpha_hat'):
        law.torque(0.0, 0.0, 0.0, 0.0, 0.0, [0.3, 0.2])
    with pytest.raises(ValueError, match='finite'):
        law.torque(0.0, 0.0, 0.0, 0.0, 0.0, [0.3, float('inf'), 0.0])
    with pytest.raises(ValueError, match='J'):
        FrictionCompensatingPD(ControllerGains(), 0.0, 2.4)
    with pytest.raises(ValueError, match='gains'):
        FrictionCompensatingPD({'kp': 1.0}, 0.01, 2.4)
