"""The paper's reference: values and exact derivatives against finite differences of theta_r itself."""
import re

import numpy as np
import pytest

from rukf_ros.control.reference import PaperReference


def test_paper_values():
    ref = PaperReference()
    t = np.array([0.0, 0.25, 25.25, 50.0, 12.3])
    theta = ref.evaluate(t).theta
    expected = 2.8 * np.sin(0.02 * np.pi * t) * np.sin(2 * np.pi * t)
    np.testing.assert_allclose(theta, expected, rtol=0, atol=1e-15)
    assert theta[2] == pytest.approx(2.8 * np.sin(0.505 * np.pi), abs=1e-12)  # envelope near its peak


@pytest.mark.parametrize('params', [{}, {'amplitude': 1.3, 'envelope_hz': 0.2, 'carrier_hz': 3.0}])
def test_derivatives_match_central_differences(params):
    ref = PaperReference(**params)
    t = np.linspace(0.0, 60.0, 2001)
    h = 1e-5
    s = ref.evaluate(t)
    omega_fd = (ref.evaluate(t + h).theta - ref.evaluate(t - h).theta) / (2 * h)
    alpha_fd = (ref.evaluate(t + h).omega - ref.evaluate(t - h).omega) / (2 * h)
    scale_w = np.max(np.abs(s.omega))
    scale_a = np.max(np.abs(s.alpha))
    assert np.max(np.abs(s.omega - omega_fd)) < 1e-7 * scale_w
    assert np.max(np.abs(s.alpha - alpha_fd)) < 1e-7 * scale_a


def test_vectorised_shape_and_scalar():
    ref = PaperReference()
    out = ref.evaluate(np.zeros((4, 3)))
    assert out.theta.shape == out.omega.shape == out.alpha.shape == (4, 3)
    scalar = ref.evaluate(0.3)
    assert np.ndim(scalar.theta) == 0


def test_envelope_minima_every_50_s():
    ref = PaperReference()
    assert ref.envelope_half_period == pytest.approx(50.0)
    np.testing.assert_allclose(ref.envelope(np.array([0.0, 50.0, 100.0, 350.0])), 0.0, atol=1e-12)
    assert ref.envelope(25.0) == pytest.approx(1.0)


@pytest.mark.parametrize('bad, message', [
    ({'amplitude': float('nan')}, 'amplitude: must be finite (got nan)'),
    ({'amplitude': 2e3}, 'amplitude: must be >= -1000 and <= 1000 (got 2000.0)'),   # the node's range
    ({'envelope_hz': -1.0}, 'envelope_hz: must be >= 0 and <= 1000 (got -1.0)'),
    ({'carrier_hz': float('inf')}, 'carrier_hz: must be finite (got inf)'),
    ({'carrier_hz': 5e3}, 'carrier_hz: must be >= 0 and <= 1000'),
    ({'envelope_hz': '0.01'}, "envelope_hz: expected a number, got '0.01'"),
])
def test_bad_parameters_are_refused_naming_the_field(bad, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        PaperReference(**bad)
