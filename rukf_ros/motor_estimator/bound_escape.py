"""Leaving a bound of omega_s on the data's word: a challenger restarted off the bound, kept if it explains the
measurements better (a likelihood-ratio test between two hypotheses run side by side).

Why (docs/algorithms.md, "Leaving a bound of omega_s"): at either bound of log omega_s the friction law hardly
depends on omega_s (near the upper bound the Stribeck term is a constant at every velocity seen, near the lower one
it is gone), so the likelihood is flat there and a filter that reached the bound stays. The parameter memory
(parameter_memory.py) brings the variances back up, but not always the estimate: after a glitch in the reported
effort the iterated RUKF sat at omega_s = 100 with alpha = [-1.39, 1.77, 0.01] -- alpha0 + alpha1 fitted as one
Coulomb term, a local optimum that only a joint move of alpha0, alpha1 and omega_s leaves -- and the UKF from the
biased start 0.01 settled at 0.001 with alpha1 < 0 for good.

The rule: once the estimate of omega_s has stayed within a factor ``AT_BOUND`` of a bound for ``dwell`` seconds, a
second estimator (the challenger) starts from the incumbent's angle and velocity, with the friction parameters and
log omega_s back at the prior's mean and variance (omega_s at the configured initial value, or at the geometric
middle of the bounds when that value is itself within ``FAR_FROM_BOUND`` of the bound: a restart where the trap
is would fall into it again). Both take every sample for ``trial`` seconds; over its second half (the first is the
challenger's transient) each sums the log-likelihood of its one-step innovations, ``-(NIS + log 2 pi S) / 2``. The
challenger replaces the incumbent if its sum is larger. Otherwise it is dropped, and the next trial waits twice as
long (up to ``MAX_BACKOFF`` dwells): where the truth is at a bound the trials become rare and never change the
estimate. The published estimate is the incumbent's throughout; the trial costs a second filter step per sample.
"""
import math

import numpy as np

from rukf_ros.motor_estimator.nis_monitor import innovation_log_likelihood

#: "At a bound": omega_s_hat within this factor of omega_s_min or omega_s_max.
AT_BOUND = 1.5
#: The challenger restarts at the configured omega_s unless that is within this factor of the trapping bound.
FAR_FROM_BOUND = 10.0
#: A lost trial doubles the wait before the next, up to this many dwells.
MAX_BACKOFF = 16


class BoundEscape:
    """The trials of one estimator (module docstring). ``make_challenger()`` returns a fresh estimator of the same
    configuration (a :class:`~rukf_ros.motor_estimator.friction_estimator.FrictionEstimator` without an escape of
    its own); ``log_bounds`` ``(lower, upper)`` of log omega_s; ``prior_mean`` (6,), ``prior_cov`` (6, 6): the
    configured initial estimate; ``dwell``, ``trial`` (s) > 0."""

    def __init__(self, make_challenger, log_bounds, prior_mean, prior_cov, dwell: float, trial: float):
        self.make_challenger = make_challenger
        self.log_lower, self.log_upper = (float(b) for b in log_bounds)
        self.prior_mean = np.array(prior_mean, dtype=float)
        self.prior_cov = np.array(prior_cov, dtype=float)
        self.dwell, self.trial = float(dwell), float(trial)
        self.trials = 0          # trials started (diagnostics, tests)
        self.escapes = 0         # trials the challenger won
        self.reset()

    def reset(self) -> None:
        """Forget the dwell and any trial running (the estimator was reset or retuned)."""
        self.challenger = None
        self._since: float | None = None       # when omega_s_hat last came to a bound
        self._backoff = 1
        self._start = self._scored_from = 0.0
        self._scores = np.zeros(2)             # log-likelihood sums: incumbent, challenger

    @property
    def running(self) -> bool:
        """Whether a trial is under way."""
        return self.challenger is not None

    def _bound_near(self, log_omega_s: float) -> float | None:
        margin = math.log(AT_BOUND)
        if log_omega_s <= self.log_lower + margin:
            return self.log_lower
        if log_omega_s >= self.log_upper - margin:
            return self.log_upper
        return None

    def _start_trial(self, stamp: float, mean: np.ndarray, cov: np.ndarray, bound: float, state) -> None:
        x0 = self.prior_mean.copy()
        x0[:2] = mean[:2]
        if abs(x0[5] - bound) <= math.log(FAR_FROM_BOUND) * (1 + 1e-9):     # (10x itself: within)
            x0[5] = 0.5 * (self.log_lower + self.log_upper)
        P0 = self.prior_cov.copy()
        P0[:2, :] = 0.0
        P0[:, :2] = 0.0
        P0[:2, :2] = cov[:2, :2]
        challenger = self.make_challenger()
        challenger.reset(x0=x0, P0=P0)
        challenger.resume_after(state)
        self.challenger = challenger
        self._start, self._scored_from = stamp, stamp + 0.5 * self.trial
        self._scores[:] = 0.0
        self.trials += 1

    def after_step(self, stamp: float, angle: float, torque: float, incumbent):
        """After the incumbent took the sample (its filter's ``last_nis`` / ``last_innovation`` are this step's):
        step the challenger, score both, end the trial when due. Returns the challenger when it has won (the
        caller takes its state), else None."""
        filt = incumbent.filter
        if self.challenger is None:
            log_omega_s = float(filt.mean[5])
            bound = self._bound_near(log_omega_s)
            if bound is None:
                self._since = None
            elif self._since is None:
                self._since = stamp
            elif stamp - self._since >= self.dwell * self._backoff:
                self._start_trial(stamp, np.asarray(filt.mean), np.asarray(filt.cov), bound, incumbent)
            return None
        try:
            self.challenger.step_values(stamp, angle, torque)
        except ValueError:          # the challenger cannot take what the incumbent took: it has lost
            self._lost(stamp)
            return None
        if stamp >= self._scored_from:
            self._scores += (_log_likelihood(filt), _log_likelihood(self.challenger.filter))
        if stamp - self._start < self.trial:
            return None
        incumbent_score, challenger_score = self._scores
        if challenger_score > incumbent_score:
            winner = self.challenger
            self.escapes += 1
            self.reset()
            return winner
        self._lost(stamp)
        return None

    def _lost(self, stamp: float) -> None:
        self.challenger = None
        self._since = stamp
        self._backoff = min(2 * self._backoff, MAX_BACKOFF)


def _log_likelihood(filt) -> float:
    """The log density of a filter's last scalar innovation (:func:`innovation_log_likelihood`); 0 when undefined."""
    nis = float(filt.last_nis)
    innovation = float(np.asarray(filt.last_innovation).reshape(-1)[0])
    if not (nis > 0.0 and math.isfinite(nis)) or innovation == 0.0:
        return 0.0
    return float(innovation_log_likelihood(innovation, nis))
