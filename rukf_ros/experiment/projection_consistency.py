"""How the bound projection treats the covariance, measured: a Monte Carlo with a closed-form posterior.

The filters' bound handling (:func:`rukf_ros.estimation.constraints.project_mean`) moves the mean onto the bounds
and leaves the covariance as it is. Whether that is consistent is measured here where the truth is exact: a
linear-Gaussian problem whose parameters are physically non-negative.

- The truth ``x`` (d,) is drawn from the prior ``N(m0, P0)`` truncated to ``x >= 0`` (rejection), so that every
  truth satisfies the bound, as a friction coefficient does; ``m0`` lies close to the bound compared with the
  prior std, so the unconstrained posterior mean is often negative.
- A few noisy linear measurements ``y = H x + v``; the unconstrained posterior ``N(m, P)`` is the Kalman update
  in closed form. The projected estimate is ``project_mean(m, P, x >= 0)``.
- Per trial: the squared error, and the normalised estimation error squared (NEES)
  ``(x_hat - x)^T P^-1 (x_hat - x)`` with ``P`` (the covariance left as is). A consistent (estimate, covariance)
  pair has mean NEES ``d``; smaller means the covariance is conservative, larger that it is overconfident.
- As the alternative treatment, the truncated Gaussian (the exact posterior given the bound): its mean and
  covariance from ``samples`` draws of ``N(m, P)`` per trial, those outside the bounds rejected, and the
  NEES of its mean in its own covariance.

:func:`measure` returns the figures; ``python -m rukf_ros.experiment.projection_consistency`` prints them.
"""
from dataclasses import dataclass

import numpy as np

from rukf_ros.estimation.constraints import Bounds, project_mean


@dataclass(frozen=True)
class ConsistencyResult:
    """Means over the trials (``d`` is the state dimension, the consistent NEES)."""

    d: int
    trials: int
    active_fraction: float          # trials whose unconstrained mean violates a bound
    rmse_unconstrained: float
    rmse_projected: float
    rmse_truncated: float
    nees_unconstrained: float       # mean NEES of m in P: d when the posterior is right
    nees_projected: float           # of the projected mean in P (covariance left as is)
    nees_projected_active: float    # the same over the trials with an active bound only
    nees_truncated: float           # of the truncated-Gaussian mean in its own covariance

    def table(self) -> str:
        rows = [('unconstrained mean, P', self.rmse_unconstrained, self.nees_unconstrained),
                ('projected mean, P left as is', self.rmse_projected, self.nees_projected),
                ('truncated-Gaussian mean and covariance', self.rmse_truncated, self.nees_truncated)]
        lines = [f'| estimate | RMS error | mean NEES (consistent: {self.d:d}) |', '|---|---|---|']
        lines += [f'| {name} | {rmse:.4f} | {nees:.3f} |' for name, rmse, nees in rows]
        return '\n'.join(lines)


def _truncated_draws(rng, mean, cov, size):
    """Truth draws from ``N(mean, cov)`` restricted to ``x >= 0`` (rejection), shape (size, d)."""
    out = []
    while sum(len(block) for block in out) < size:
        draws = rng.multivariate_normal(mean, cov, size=4 * size)
        out.append(draws[(draws >= 0).all(axis=1)])
    return np.concatenate(out)[:size]


def measure(trials: int = 4000, d: int = 3, measurements: int = 2, samples: int = 4000,
            seed: int = 0) -> ConsistencyResult:
    """Run the Monte Carlo (see the module docstring). Deterministic for a given ``seed``."""
    rng = np.random.default_rng(seed)
    prior_std = np.linspace(1.0, 2.0, d)
    correlation = 0.5 ** np.abs(np.subtract.outer(np.arange(d), np.arange(d)))
    P0 = correlation * np.outer(prior_std, prior_std)
    m0 = 0.3 * prior_std                                   # close to the bound: the posterior often crosses it
    H = rng.standard_normal((measurements, d))
    R = np.eye(measurements)
    bounds = Bounds.on(d, lower={i: 0.0 for i in range(d)})
    # The posterior covariance does not depend on the data: one Kalman gain for every trial.
    S = H @ P0 @ H.T + R
    K = np.linalg.solve(S, H @ P0).T
    P = P0 - K @ S @ K.T
    P = 0.5 * (P + P.T)
    P_inv = np.linalg.inv(P)
    truths = _truncated_draws(rng, m0, P0, trials)
    noise = rng.standard_normal((trials, measurements))
    err = {key: np.empty((trials, d)) for key in ('unconstrained', 'projected', 'truncated')}
    nees_truncated = np.empty(trials)
    active = np.zeros(trials, dtype=bool)
    chol = np.linalg.cholesky(P)
    for k, x in enumerate(truths):
        y = H @ x + noise[k]
        m = m0 + K @ (y - H @ m0)
        projected = project_mean(m, P, bounds)
        active[k] = not bounds.satisfied(m)
        draws = m + rng.standard_normal((samples, d)) @ chol.T
        kept = draws[(draws >= 0).all(axis=1)]
        if len(kept) < d + 2:                              # the posterior's mass is all but outside: keep m, P
            t_mean, t_cov = projected, P
        else:
            t_mean, t_cov = kept.mean(axis=0), np.cov(kept, rowvar=False)
        err['unconstrained'][k] = m - x
        err['projected'][k] = projected - x
        err['truncated'][k] = t_mean - x
        e = t_mean - x
        nees_truncated[k] = e @ np.linalg.solve(t_cov + 1e-12 * np.eye(d), e)

    def nees(e):
        return np.einsum('ij,jk,ik->i', e, P_inv, e)

    def rmse(e):
        return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))

    projected_nees = nees(err['projected'])
    return ConsistencyResult(
        d=d, trials=trials, active_fraction=float(active.mean()),
        rmse_unconstrained=rmse(err['unconstrained']), rmse_projected=rmse(err['projected']),
        rmse_truncated=rmse(err['truncated']),
        nees_unconstrained=float(nees(err['unconstrained']).mean()), nees_projected=float(projected_nees.mean()),
        nees_projected_active=float(projected_nees[active].mean()) if active.any() else float('nan'),
        nees_truncated=float(np.mean(nees_truncated)))


def main() -> int:
    result = measure()
    print(f'{result.trials} trials, d = {result.d}, a bound active in {100 * result.active_fraction:.1f} %')
    print(result.table())
    print(f'projected mean, trials with an active bound only: mean NEES {result.nees_projected_active:.3f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
