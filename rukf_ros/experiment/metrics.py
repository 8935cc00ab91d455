"""Summary figures of one closed-loop trace (the columns of the paper report's table).

Definitions (all RMS over samples):
- tracking error ``theta_ref - theta`` (true angle) over the whole run, and over the *low-velocity
  stretches* where the reference envelope ``|sin(2 pi f_e t)| < LOW_VELOCITY_ENVELOPE`` (about +-3 s around
  t = 0, 50, 100, ... s for the paper's reference), also without the first stretch (t >= burn_in);
- ``alpha_rms_error``: ``hat alpha_i - alpha_i`` after ``burn_in`` seconds (meaningful when the
  estimator's basis is unbiased);
- ``alpha_std_last_period``: standard deviation of ``hat alpha_i`` over the last envelope half-period
  (50 s): how steady the estimate is;
- ``alpha_jitter_last_period``: RMS of the sample-to-sample change of ``hat alpha_i`` over the last
  period (an estimate that alternates between values from one sample to the next shows up here, not in
  a slowly varying estimate);
- ``friction_rms_error``: estimated minus true friction torque after ``burn_in``;
- ``alpha_period_repeatability``: RMS of ``hat alpha_i(t) - hat alpha_i(t - 50 s)`` over the last period,
  divided by the estimate's std over that period (<< 1: the pattern repeats every 50 s);
- ``alpha_settling_time``: the first time after which ``hat alpha_i`` stays within a fixed band around its
  final value (the mean over the last ``SETTLING_FINAL_WINDOW`` s) for the rest of the run: +-``SETTLING_BAND``
  of the true ``alpha_i``, at least ``SETTLING_FLOOR``. It counts as settled only if it then stays there for at
  least ``SETTLING_HOLD`` s; otherwise ``inf`` ("not settled": a drifting or wandering estimate never settles,
  as every signal sits near its own final value just before the end); ``nan`` for runs not longer than
  ``SETTLING_HOLD`` (not judged).
"""
import numpy as np

from rukf_ros.experiment.traces import Trace

LOW_VELOCITY_ENVELOPE = 0.2
SETTLING_BAND = 0.1                     # of the true value, each side
SETTLING_FLOOR = (0.01, 0.01, 0.001)    # N m, N m, N m s/rad
SETTLING_FINAL_WINDOW = 10.0            # s averaged for the final value
SETTLING_HOLD = 100.0                   # s in the band at least, to count as settled


def rms(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else float('nan')


def low_velocity_mask(t, envelope_hz: float, threshold: float = LOW_VELOCITY_ENVELOPE) -> np.ndarray:
    return np.abs(np.sin(2.0 * np.pi * envelope_hz * np.asarray(t))) < threshold


def settling_time(t, x, band: float, hold: float = SETTLING_HOLD,
                  final_window: float = SETTLING_FINAL_WINDOW) -> float:
    """First time after which ``x`` stays within ``+-band`` of its final value (its mean over the last
    ``final_window`` seconds) to the end of the run, if that stretch lasts at least ``hold`` seconds;
    ``inf`` if it does not (not settled), ``nan`` if the run is not longer than ``hold`` (not judged),
    ``t[0]`` if ``x`` never leaves the band."""
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    if t[-1] - t[0] <= hold:
        return float('nan')
    final = float(np.mean(x[t >= t[-1] - final_window]))
    outside = np.nonzero(np.abs(x - final) > band)[0]
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == len(t) - 1:
        return float('inf')
    settled = float(t[outside[-1] + 1])
    return settled if t[-1] - settled >= hold else float('inf')


def summarize(trace: Trace, true_alpha, initial_alpha=None, envelope_hz: float = 0.01,
              burn_in: float = 50.0) -> dict:
    """Metrics of one run (plain floats / lists, JSON-ready). See the module docstring.

    ``initial_alpha`` is the estimator's starting guess (default: the first estimate in the trace).
    """
    t = trace['t']
    true_alpha = np.asarray(true_alpha, dtype=float)
    alpha_hat = trace.alpha_hat
    initial = alpha_hat[0] if initial_alpha is None else np.asarray(initial_alpha, dtype=float)
    error = trace['theta_ref'] - trace['theta']
    low = low_velocity_mask(t, envelope_hz)
    after = t >= min(burn_in, t[-1] * 0.5)
    period = 0.5 / envelope_hz
    last_period = t > t[-1] - period
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0

    repeat = [float('nan')] * 3
    if t[-1] - t[0] >= 2 * period and dt > 0:
        lag = int(round(period / dt))
        idx = np.nonzero(last_period)[0]
        idx = idx[idx >= lag]
        for i in range(3):
            diff = alpha_hat[idx, i] - alpha_hat[idx - lag, i]
            spread = float(np.std(alpha_hat[idx, i]))
            repeat[i] = rms(diff) / spread if spread > 0 else float('nan')

    return {
        'duration': float(t[-1] - t[0] + dt),
        'rms_tracking': rms(error),
        'rms_tracking_low_velocity': rms(error[low]),
        'rms_tracking_high_velocity': rms(error[~low]),
        'rms_tracking_low_velocity_after_burn_in': rms(error[low & after]),
        'max_abs_tracking': float(np.max(np.abs(error))),
        'alpha_rms_error': [rms(alpha_hat[after, i] - true_alpha[i]) for i in range(3)],
        'alpha_std_last_period': [float(np.std(alpha_hat[last_period, i])) for i in range(3)],
        'alpha_mean_last_period': [float(np.mean(alpha_hat[last_period, i])) for i in range(3)],
        'alpha_jitter_last_period': [rms(np.diff(alpha_hat[last_period, i])) for i in range(3)],
        'alpha_initial_error': [float(abs(initial[i] - true_alpha[i])) for i in range(3)],
        'alpha_final_error': [float(abs(np.mean(alpha_hat[t >= t[-1] - 1.0, i]) - true_alpha[i]))
                              for i in range(3)],
        'alpha_period_repeatability': repeat,
        'alpha_settling_time': [settling_time(t, alpha_hat[:, i],
                                              max(SETTLING_BAND * abs(true_alpha[i]), SETTLING_FLOOR[i]))
                                for i in range(3)],
        'friction_rms_error': rms(trace['friction_hat'][after] - trace['friction_true'][after]),
        'mean_nis': float(np.mean(trace['nis'])),
    }


#: Seconds at the start of a run whose numbers a report records per run (:func:`prefix_check`).
CHECK_SECONDS = 5.0


def prefix_check(trace: Trace, seconds: float = CHECK_SECONDS) -> dict:
    """Numbers of the first ``seconds`` of a run (``seconds`` not longer than the run): the RMS tracking error and the
    estimate ``[theta_hat, omega_hat, alpha0..2_hat]`` at the last sample before ``seconds``. A seed gives the same
    trace at every duration, so a ``seconds``-long rerun of a run's command must reproduce them exactly: what a
    report's per-run table is checked with, whatever the report's run length."""
    t = trace['t']
    first = t < t[0] + seconds - 1e-9
    last = int(np.nonzero(first)[0][-1])
    error = trace['theta_ref'][first] - trace['theta'][first]
    estimate = [float(trace[name][last]) for name in ('theta_hat', 'omega_hat', 'alpha0_hat', 'alpha1_hat',
                                                       'alpha2_hat')]
    return {'seconds': float(seconds), 'rms_tracking': rms(error), 'estimate': estimate}
