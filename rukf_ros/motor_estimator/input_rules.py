"""The estimator's input rules: which encoder samples reach the filter, paired with which torque, from which state.

ONE object, :class:`InputRules`, used by the ``rukf_estimator`` node, ``rukf-bag replay`` and (its stamp
part, :class:`StampRules`) ``rukf-bag play --lock-step``: a replay reproduces a recording because the
rules are the same code, not because copies are kept in sync by hand. numpy only, no rclpy.

Stamps (integer ns) are classed against the last stamp of the *stream* (the last sample taken into the
current timeline, whether the filter then used it or gated it), ``step = stamp - last``:

================  =====================================  ==============================================
class             condition                              decision
================  =====================================  ==============================================
first             no timeline yet                        starts the timeline (and the time origin)
next              ``0 < step <= max_gap``                estimated; ``round(step / dt) - 1`` missed
duplicate         ``step == 0``                          dropped ``duplicate_stamp``
out of order      ``-time_jump_threshold <= step < 0``   dropped ``out_of_order``
suspect           ``step > max_gap`` or further back     held: the next sample decides
================  =====================================  ==============================================

A held (suspect) sample is decided by the sample after it. If that one continues the current timeline,
the held stamp was a stray (``ros2 topic pub`` stamps 0, a publisher with a wrong clock, two publishers by
mistake): it is dropped ``stamp_outlier`` and nothing is reset. If it continues the held one
(``0 < step <= max_gap`` from it), time really jumped back (simulation reset, bag loop: ``time_jump``) or
the stream resumed after a silence (``gap``): the filter is reset ONCE and both samples are estimated in
the new timeline. Otherwise the held sample is dropped ``stamp_outlier`` and the new one is held instead.
Missed samples are counted from the stream, against its sample interval (``input_period``, or learned from
the stream: :mod:`rukf_ros.motor_estimator.stamp_rules`), so messages lost in a burst (a DDS history overflow)
are visible at any stream rate, and a filter that rejects does not make the count grow with the square of the
time.

Time origin: the core estimator gets seconds since the first sample of the filter's run (ns stamps as
floats lose precision). Torque pairing: sample k is estimated with the torque command stamped with the
previous sample the filter used (the command applied over the interval); without one, the latest command
received (counted ``torque_unmatched``). Commands: non-finite or ``|u| > TORQUE_LIMIT`` are refused. A sample that
carries the torque its drive applied (``sample(..., applied=u)``, the effort field of the encoder message) uses
that instead: no pairing, no wait.

Torque known: an estimate says whether the torque it used was known (``Estimated.torque_known``): the drive's
report, the command paired by stamp, or a command received within :data:`TORQUE_KNOWN_AGE` s of stream time
before the sample (or the first sample of a run, before any torque-less one: no interval precedes it). Without
(a position-only stream, no command topic) the filter runs on a torque of 0: its angle and velocity still follow
the data, its friction parameters mean nothing, and the node does not publish them.

Continuous joints (``continuous=True``): a joint whose position wraps at +-pi is unwrapped before anything
else: each angle is moved by a multiple of 2 pi to the branch nearest the previous one (a joint turning less
than pi per sample, 3 000 rpm at 1 kHz), so a wrap is neither a jump of the state nor a reason to re-initialise,
and the estimate's angle counts whole turns. Without it, a step of about 2 pi between two samples is counted
(``wrap_suspects``) so that the node can say which parameter is missing.

Filter decisions:

* angle not finite: dropped ``non_finite``; ``|angle| > ANGLE_LIMIT``: dropped ``implausible_value``;
* NIS above ``nis_gate`` (default :data:`NIS_GATE` = 1e5, a 316-sigma innovation): dropped ``outlier``,
  the filter unchanged (the next sample is predicted across the interval). The gate is for gross errors
  (a wild angle, a torque that throws the prediction off): the reference run's largest NIS is 26, but a
  model that does not fit the data (a wrong J, a torque the estimator is not told of, a synthetic signal)
  gives NIS of 1e3-1e4 for long stretches, which the health check reports instead of the gate refusing;
* ``lost_after`` (default 5) samples gated in a row: the filter no longer explains the data: reset
  ``lost``, re-initialised from the data, and the sample is estimated by the fresh filter;
* the filter raises (``LinAlgError`` is a ``ValueError``; anything else too): dropped ``filter_error``,
  reset ``filter_error`` at once;
* the estimate is not finite, or not plausible (:func:`plausible`): dropped ``non_finite_estimate`` /
  ``implausible_estimate``, reset.

Re-initialisation from the data, after every reset: theta and omega from a robust straight line (Theil-Sen:
the median of the pairwise slopes, unmoved by a few wild samples) through the recent samples of the
timeline (the last :data:`VELOCITY_SAMPLES` within :data:`VELOCITY_SPAN` s), evaluated at the sample; the
prior's omega std is :data:`REINIT_OMEGA_STD` around the fitted value (or, from one sample alone, the
configured initial omega with :data:`WIDE_OMEGA_STD`); theta std and the friction prior as configured. The
very first start uses the configured prior unchanged (the user's statement of the start state, e.g. at
rest); if the data contradict it, the start check re-initialises: after :data:`START_CHECK_SAMPLES`
samples the filter's mean velocity over them must agree with the robust slope through them within
:data:`START_TOLERANCE` (else reset ``start_mismatch``); a prior far off in angle is gated and "lost"
re-initialises within ``lost_after`` samples. Proven in test/test_input_rules.py: started at any
``|omega| <= 50`` rad/s, every estimate from sample :data:`SETTLE_SAMPLES` on is within :data:`SPEC`
(measured: from sample 12 on).

Filter health (:meth:`InputRules.health`): ``error`` while samples are being rejected, ``warn`` when the
mean NIS of the last :data:`NIS_WINDOW` samples has stayed outside its chi-square band
(:func:`nis_band`) for :data:`NIS_WINDOW` samples in a row, else ``ok``.
"""
import math
from collections import Counter, OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from rukf_ros.control.supervisor import TIME_JUMP_THRESHOLD
from rukf_ros.estimation.filter_base import OutlierRejected
from rukf_ros.motor_estimator.friction_estimator import EstimateRow, FrictionEstimator
from rukf_ros.motor_estimator.nis_monitor import NIS_WINDOW, NisMonitor, nis_band  # noqa: F401 (re-exported)
from rukf_ros.motor_estimator.stamp_rules import DROP, MAX_GAP, RESET, USE, StampRules  # noqa: F401 (re-exported)
from rukf_ros.settings import setting, validate_fields

#: Default NIS gate (1 measurement dimension): gross errors only (module docstring).
NIS_GATE = 1e5
#: Samples gated in a row after which the filter counts as lost (reset and re-initialised).
LOST_AFTER = 5
#: Upper bound of ``max_gap`` (s): prediction sub-steps every ``max_substep``, so a gap costs
#: ``gap / max_substep`` model steps; beyond a minute the motor's state is unknown anyway.
MAX_GAP_LIMIT = 60.0
#: Largest plausible magnitudes: an encoder angle (rad, 1.6e8 turns), a torque command (N m), a velocity
#: estimate (rad/s, 95 000 rpm), a friction parameter, a standard deviation; and the largest distance of
#: the angle estimate from the angle it was just updated with (rad).
ANGLE_LIMIT = 1e9
TORQUE_LIMIT = 1e4
OMEGA_LIMIT = 1e4
ALPHA_LIMIT = 1e3
STD_LIMIT = 1e6
THETA_RESIDUAL_LIMIT = 1.0
#: Re-initialisation: samples and time span (s) the velocity is fitted from; prior std of omega (rad/s)
#: around a fitted velocity and without one.
VELOCITY_SAMPLES = 10
VELOCITY_SPAN = 0.02
REINIT_OMEGA_STD = 3.0
WIDE_OMEGA_STD = 50.0
#: The cold-start guarantee (test/test_input_rules.py): from sample SETTLE_SAMPLES after the start on,
#: |theta error| <= SPEC['theta'] rad and |omega error| <= SPEC['omega'] rad/s, for |omega| <= 50 rad/s.
SETTLE_SAMPLES = 100
SPEC = {'theta': 5e-3, 'omega': 1.0}
#: Start check: this many samples after a start from the configured prior, the filter's mean velocity over
#: them must agree with the robust slope through them within START_TOLERANCE rad/s, else it re-initialises.
START_CHECK_SAMPLES = 10
START_TOLERANCE = 0.5
#: The latest command counts as the torque applied before a sample it did not pair with for this long (s of
#: stream time); older, the sample's torque is unknown.
TORQUE_KNOWN_AGE = 0.1
#: A step between two samples within this of +-2 pi (rad) looks like a wrapping joint (``wrap_suspects``).
WRAP_TOLERANCE = 0.5



@dataclass(frozen=True)
class InputRuleSettings:
    """The rules' settings (SI units); validated, ``ValueError`` names the field."""

    # Declared once here; the estimator node's parameters of the same names are these declarations.
    time_jump_threshold: float = setting(
        TIME_JUMP_THRESHOLD, 'a stamp this much before the previous one is held and resets the filter if the '
        'next sample confirms it; a smaller step back is dropped as reordered', unit='s', positive=True,
        maximum=MAX_GAP_LIMIT, runtime=True)
    max_gap: float = setting(
        MAX_GAP, 'longest gap bridged by prediction; a longer one is held and resets the filter if the next '
        'sample confirms it; at least 10 samples at 1 kHz (keep it well above the sample period, or every sample '
        'is a gap)', unit='s', minimum=0.01, maximum=MAX_GAP_LIMIT, runtime=True)
    nis_gate: float | None = NIS_GATE  # None: no gate
    lost_after: int = LOST_AFTER
    torque_history: int | None = 256  # commands remembered for pairing (None: all)
    input_period: float = setting(
        0.0, "the encoder stream's sample interval that samples_missed and the diagnostics count against; "
        '0 = learned from the stream (the median of its recent steps: any rate, with jitter); the filter itself '
        'always steps by the stamps', unit='s', minimum=0.0, maximum=MAX_GAP_LIMIT, runtime=True)
    continuous: bool = False             # the joint's position wraps at +-pi: unwrap it

    def __post_init__(self):
        validate_fields(self)       # the declared fields (time_jump_threshold, max_gap, input_period)
        if self.nis_gate is not None and not (isinstance(self.nis_gate, (int, float)) and self.nis_gate > 0
                                              and math.isfinite(self.nis_gate)):
            raise ValueError(f'nis_gate must be a finite number > 0 or None, got {self.nis_gate!r}')
        if not isinstance(self.lost_after, int) or self.lost_after < 1:
            raise ValueError(f'lost_after must be an integer >= 1, got {self.lost_after!r}')
        if self.torque_history is not None and (not isinstance(self.torque_history, int) or self.torque_history < 1):
            raise ValueError(f'torque_history must be an integer >= 1 or None, got {self.torque_history!r}')

    def replace(self, **changes) -> 'InputRuleSettings':
        """A copy with ``changes`` applied (and validated)."""
        return replace(self, **changes)


class Estimated(NamedTuple):
    """One estimate: the sample's stamp (ns), its 12 numbers (an ``EstimateRow`` of friction_estimator), the
    caller's tag of the sample, the NIS of its update, and whether the torque it used was known (module
    docstring)."""
    stamp_ns: int
    values: EstimateRow
    tag: object
    nis: float
    torque_known: bool = True


def plausible(values: EstimateRow, angle: float) -> bool:
    """Whether an estimate row is finite and within the plausible limits."""
    theta, omega, friction, theta_std, omega_std, friction_std, a0, a1, a2, s0, s1, s2 = values
    return (abs(theta - angle) <= THETA_RESIDUAL_LIMIT and abs(omega) <= OMEGA_LIMIT
            and abs(a0) <= ALPHA_LIMIT and abs(a1) <= ALPHA_LIMIT and abs(a2) <= ALPHA_LIMIT
            and 0.0 <= theta_std <= STD_LIMIT and 0.0 <= omega_std <= STD_LIMIT
            and 0.0 <= friction_std <= STD_LIMIT and 0.0 <= s0 <= STD_LIMIT and 0.0 <= s1 <= STD_LIMIT
            and 0.0 <= s2 <= STD_LIMIT and math.isfinite(friction))   # (NaN fails every comparison)


def robust_line(stamps_ns, angles, at_ns: int) -> tuple[float, float]:
    """Theil-Sen line through (stamps (m,), angles (m,)), m >= 2: ``(angle at at_ns, slope rad/s)``."""
    t = (np.asarray(stamps_ns, dtype=np.int64) - at_ns) * 1e-9
    y = np.asarray(angles, dtype=float)
    i, j = np.triu_indices(len(t), k=1)
    slope = float(np.median((y[j] - y[i]) / (t[j] - t[i])))
    return float(np.median(y - slope * t)), slope


class InputRules:
    """The rules of the module docstring around one :class:`FrictionEstimator`.

    ``sample(stamp_ns, angle, tag)`` -> list of :class:`Estimated` (none, one, or two when a held sample is
    confirmed); ``torque(stamp_ns, effort)`` records a command. ``on_drop(reason)`` and
    ``on_reset(cause)`` are told of each drop and reset. Counters: ``received`` = ``used`` +
    ``sum(dropped.values())`` + ``held`` at all times; ``resets`` by cause, ``samples_missed``,
    ``torque_unmatched``.
    """

    def __init__(self, estimator: FrictionEstimator, settings: InputRuleSettings = InputRuleSettings(), *,
                 on_drop: Callable[[str], None] | None = None,
                 on_reset: Callable[[str], None] | None = None):
        self.settings = settings
        self.use_estimator(estimator)
        self._stamps = StampRules(settings.time_jump_threshold, settings.max_gap, settings.input_period)
        self._on_drop, self._on_reset = on_drop, on_reset
        self._torques: OrderedDict[int, float] = OrderedDict()
        self.latest_torque = 0.0
        self.latest_torque_ns: int | None = None   # stamp of the latest command (None: none yet)
        self._last_angle: float | None = None      # the last angle offered (unwrapped if continuous)
        self.wrap_suspects = 0
        self.torque_unknown = 0                   # estimates made without a known torque
        self.start_velocity: float | None = None   # robust slope through the first START_CHECK_SAMPLES
        self.previous_ns: int | None = None   # last sample the filter used (its command is paired next)
        self.epoch_ns: int | None = None      # time origin of the filter's run
        self.wait_for_torque = True              # False after an unmatched sample, until one matches again
        self._recent: deque = deque(maxlen=VELOCITY_SAMPLES)   # (stamp_ns, angle) of the timeline
        self._reinitialise_next = False
        self._start_omegas: list | None = []   # filter velocities since a configured-prior start
        self.streak = 0                          # samples gated in a row
        self.received = self.used = 0
        self.dropped: Counter = Counter()
        self.resets: Counter = Counter()
        self.samples_missed = 0
        self.torque_unmatched = 0
        self.last_error = ''
        self.nis = NisMonitor()

    # -- configuration ---------------------------------------------------------------------------
    def use_estimator(self, estimator: FrictionEstimator) -> None:
        """Continue with another estimator (e.g. rebuilt with new noise levels), gated as configured."""
        self.estimator = estimator
        estimator.filter.nis_gate = self.settings.nis_gate

    def configure(self, **changes) -> None:
        """Change settings (validated) without losing the state."""
        self.settings = self.settings.replace(**changes)
        self.estimator.filter.nis_gate = self.settings.nis_gate
        self._stamps.configure(self.settings.time_jump_threshold, self.settings.max_gap, self.settings.input_period)

    # -- torque commands -------------------------------------------------------------------------
    def torque(self, stamp_ns: int, effort: float, *, latest: bool = True, store: bool = True) -> str | None:
        """Take the command stamped ``stamp_ns``: ``store`` it for pairing, make it the ``latest``; returns
        the reason it is refused, or None."""
        if not math.isfinite(effort):
            return 'non_finite'
        if abs(effort) > TORQUE_LIMIT:
            return 'implausible_value'
        if latest:
            self.latest_torque = effort
            self.latest_torque_ns = stamp_ns
        if not store:
            return None
        torques = self._torques
        torques[stamp_ns] = effort
        limit = self.settings.torque_history
        if limit is not None:
            while len(torques) > limit:
                torques.popitem(last=False)
        return None

    def awaiting_torque(self, stamp_ns: int) -> bool:
        """Whether a sample stamped ``stamp_ns`` would be paired with a command not received yet (worth a
        bounded wait, as the command travels on another topic)."""
        previous = self.previous_ns
        return (previous is not None and self.wait_for_torque and stamp_ns > previous
                and previous not in self._torques)

    # -- samples ---------------------------------------------------------------------------------
    @property
    def input_interval(self) -> float | None:
        """The stream's sample interval (s) missed samples are counted against, None until learned."""
        return self._stamps.interval

    @property
    def held(self) -> int:
        """1 while a suspect sample waits for the next one to decide it, else 0."""
        return 0 if self._stamps.held is None else 1

    @property
    def held_tag(self):
        """The tag of the held sample, or None."""
        return None if self._stamps.held is None else self._stamps.held[1][1]

    def sample(self, stamp_ns: int, angle: float, tag=None, applied: float | None = None) -> list[Estimated]:
        """Apply the rules to one encoder sample; the estimates it produces (module docstring).

        ``applied``: the torque the drive reports it applied over the interval that ends at this sample (the
        effort field of the encoder JointState). Given, it is used as it is, with no pairing and no wait: a
        command that arrived late was not applied, and the drive's report says so.
        """
        self.received += 1
        if not math.isfinite(angle) or (applied is not None and not math.isfinite(applied)):
            self._drop('non_finite')
            return []
        if abs(angle) > ANGLE_LIMIT or (applied is not None and abs(applied) > TORQUE_LIMIT):
            self._drop('implausible_value')
            return []
        angle = self._unwrap(angle)
        out = []
        actions = self._stamps.offer(stamp_ns, (angle, tag, applied))
        for n, action in enumerate(actions):
            kind = action[0]
            if kind is USE:
                _, stamp, (value, item_tag, item_applied), missed = action
                self.samples_missed += missed
                estimate = self._use(stamp, value, item_tag, item_applied)
                if estimate is not None:
                    out.append(estimate)
            elif kind is DROP:
                self._drop(action[2])
            else:
                self._reset(action[1])
                # A new timeline: its velocity comes from the samples that start it (held and confirming).
                self._recent.clear()
                self._recent.extend((later[1], later[2][0]) for later in actions[n + 1:] if later[0] is USE)
        return out

    def _unwrap(self, angle: float) -> float:
        """The angle on the branch nearest the previous one (continuous), else as it is (module docstring)."""
        last = self._last_angle
        if last is not None:
            if self.settings.continuous:
                angle += 2.0 * math.pi * round((last - angle) / (2.0 * math.pi))
            elif abs(abs(angle - last) - 2.0 * math.pi) < WRAP_TOLERANCE:
                self.wrap_suspects += 1
        self._last_angle = angle
        return angle

    def _use(self, stamp: int, angle: float, tag, applied: float | None = None) -> Estimated | None:
        recent = self._recent
        if not recent or recent[-1][0] < stamp:
            recent.append((stamp, angle))
            if self.start_velocity is None and len(recent) == START_CHECK_SAMPLES:
                self.start_velocity = robust_line([p[0] for p in recent], [p[1] for p in recent], stamp)[1]
        previous = self.previous_ns
        torque = self.latest_torque
        latest_ns = self.latest_torque_ns
        torque_known = latest_ns is not None and stamp - latest_ns <= TORQUE_KNOWN_AGE * 1e9
        if previous is None and not self.torque_unknown:
            torque_known = True     # a run's first sample: predicted from the prior, no torque interval yet
        if applied is not None:
            torque, torque_known = applied, True
        elif previous is not None:
            matched = self._torques.get(previous)
            if matched is None:
                self.torque_unmatched += 1
                self.wait_for_torque = False
            else:
                torque, torque_known = matched, True
                self.wait_for_torque = True
        values = self._filter(stamp, angle, torque)
        if values is OutlierRejected:
            self.streak += 1
            if self.streak < self.settings.lost_after:
                self._drop('outlier')
                return None
            self._reset('lost')
            values = self._filter(stamp, angle, torque)
            if values is OutlierRejected:
                self._drop('outlier')
                return None
        if values is None:
            return None
        self.streak = 0
        self.previous_ns = stamp
        self.used += 1
        nis = float(self.estimator.filter.last_nis)
        self.nis.add(nis)
        if self._start_omegas is not None:
            self._check_start(self._start_omegas, stamp, values.omega)
        self.torque_unknown += int(not torque_known)
        return Estimated(stamp, values, tag, nis, torque_known)

    def _check_start(self, omegas: list, stamp: int, omega: float) -> None:
        """The start check of the module docstring (after a start from the configured prior): ``omegas`` are the
        filter velocities since the start (``_start_omegas``), ``omega`` the newest."""
        omegas.append(omega)
        if len(omegas) < START_CHECK_SAMPLES:
            return
        self._start_omegas = None
        points = list(self._recent)[-START_CHECK_SAMPLES:]
        if len(points) < 2 or stamp - points[0][0] > VELOCITY_SPAN * 1e9:
            return
        _, slope = robust_line([p[0] for p in points], [p[1] for p in points], stamp)
        if abs(sum(omegas) / len(omegas) - slope) > START_TOLERANCE:
            self._reset('start_mismatch')

    def _filter(self, stamp: int, angle: float, torque: float):
        """The estimator's row for the sample, OutlierRejected (the class) if gated, None if it failed
        (dropped and reset)."""
        if self._reinitialise_next:
            self._reinitialise(stamp, angle)
        if self.epoch_ns is None:
            self.epoch_ns = stamp
        try:
            with np.errstate(all='ignore'):   # overflow shows up as a non-finite estimate below
                values = self.estimator.step_values((stamp - self.epoch_ns) * 1e-9, angle, torque)
        except OutlierRejected:
            return OutlierRejected
        except Exception as exc:  # noqa: BLE001 -- a sample must never take the caller down
            self.last_error = f'{type(exc).__name__}: {exc}'
            self._drop('filter_error')
            self._reset('filter_error')
            return None
        if not plausible(values, angle):
            finite = all(math.isfinite(v) for v in values)
            self._drop('implausible_estimate' if finite else 'non_finite_estimate')
            self._reset('implausible_estimate' if finite else 'non_finite_estimate')
            return None
        return values

    def _reinitialise(self, stamp: int, angle: float) -> None:
        config = self.estimator.config
        span = VELOCITY_SPAN * 1e9
        points = [(s, a) for s, a in self._recent if abs(stamp - s) <= span]
        if len(points) >= 2:
            theta, omega = robust_line([s for s, _ in points], [a for _, a in points], stamp)
            omega_std = REINIT_OMEGA_STD
            if not (math.isfinite(theta) and math.isfinite(omega)) or abs(omega) > OMEGA_LIMIT:
                theta, omega, omega_std = angle, config.initial_omega, WIDE_OMEGA_STD
        else:
            theta, omega, omega_std = angle, config.initial_omega, WIDE_OMEGA_STD
        std = np.array(config.initial_std)
        std[1] = max(std[1], omega_std)
        # The state one nominal step before the sample: the first step predicts over dt from it.
        x0 = np.array([theta - omega * config.dt, omega, *config.initial_alpha])
        self.estimator.reset(x0=x0, P0=np.diag(std ** 2))
        self._reinitialise_next = False
        self._start_omegas = None

    def restart(self, cause: str) -> None:
        """Reset the filter (counted under ``cause``): the next sample re-initialises it from the data."""
        self._reset(cause)

    def _drop(self, reason: str) -> None:
        self.dropped[reason] += 1
        if self._on_drop is not None:
            self._on_drop(reason)

    def _reset(self, cause: str) -> None:
        self.estimator.reset()
        self._reinitialise_next = True
        self.previous_ns = self.epoch_ns = None
        self.wait_for_torque = True
        self.streak = 0
        self.nis.clear()
        self.resets[cause] += 1
        if self._on_reset is not None:
            self._on_reset(cause)

    # -- health ----------------------------------------------------------------------------------
    @property
    def nis_samples(self) -> int:
        """Samples in :attr:`nis_mean`."""
        return self.nis.samples

    @property
    def nis_mean(self) -> float | None:
        """Mean NIS of the filter's last (up to NIS_WINDOW) samples since the last reset, or None."""
        return self.nis.mean

    def health(self) -> tuple[str, str]:
        """``(level, message)``: level ``ok``, ``warn`` or ``error`` (module docstring)."""
        if self.streak:
            return 'error', (f'rejecting samples: {self.streak} in a row above the NIS gate '
                             f'{self.settings.nis_gate:g}')
        problem = self.nis.problem()
        return ('warn', problem) if problem else ('ok', '')

    def counts(self) -> dict:
        """Every counter, for stats and diagnostics."""
        return {'received': self.received, 'used': self.used, 'dropped': dict(self.dropped), 'held': self.held,
                'resets': dict(self.resets), 'samples_missed': self.samples_missed,
                'torque_unmatched': self.torque_unmatched, 'torque_unknown': self.torque_unknown,
                'wrap_suspects': self.wrap_suspects}
