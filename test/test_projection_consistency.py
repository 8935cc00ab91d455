"""The bound projection's covariance treatment, measured on a linear-Gaussian problem with an exact posterior
(rukf_ros.experiment.projection_consistency): the set-up is validated by the truncated-Gaussian posterior being
consistent (mean NEES = d within Monte Carlo error), and the projected mean with the covariance left as is is
more accurate than the unconstrained mean and conservative, never overconfident."""
import math

from rukf_ros.experiment.projection_consistency import measure


def test_projection_with_the_covariance_left_as_is_is_accurate_and_conservative():
    result = measure(trials=1500, samples=3000, seed=1)
    print(result.table(), f'\nactive {result.active_fraction:.3f}, active-only NEES {result.nees_projected_active:.3f}')
    # NEES of a consistent d-dimensional estimate: mean d, variance about 2d; 1500 trials -> std of the mean ~0.063.
    tolerance = 4 * math.sqrt(2 * result.d / result.trials)
    assert abs(result.nees_truncated - result.d) < tolerance + 0.05     # + the per-trial sampling of its moments
    assert 0.1 < result.active_fraction < 0.5                            # the bound matters in this problem
    assert result.rmse_truncated < result.rmse_projected < result.rmse_unconstrained
    assert result.nees_projected < result.nees_unconstrained < result.d
