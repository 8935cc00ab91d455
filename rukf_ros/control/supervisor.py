"""What the controller decides about its inputs before the law runs (plain Python, no rclpy).

Three independent rules, each fed by the node with plain numbers:

* :class:`StampTimeline` -- which state estimates are used, by their stamps: duplicates and small
  steps back are dropped; a jump (a step back past the threshold, or a step forward the receiving
  clock did not make too) is adopted as a new timeline -- the reference restarts -- only once
  ``confirmations`` consecutive estimates continue it, so one stray stamp (or a second estimator on
  other stamps) is dropped instead of restarting the reference. It also gives each used estimate its
  reference time (stamp minus the timeline's origin), which is never undefined.
* :class:`Watchdog` -- the stage (``normal``, ``no_compensation``, ``zero_torque``) from the time since
  the last used estimate *arrived*, on the receiving node's clock: a sender's stamp is never trusted
  for staleness. A stage is entered as soon as the age passes its timeout; coming back is one stage
  at a time and to ``normal`` only after the estimates have stayed fresh for ``recovery_time``
  (hysteresis), so estimates arriving just slower than ``stale_timeout`` hold ``no_compensation``
  instead of flapping.
* :class:`EstimateAge` -- whether a used estimate is too old to act on, from its *stamp*: older than
  ``max_age_s`` on the receiving clock (``now - stamp``), it was computed from a sample the graph has long
  passed (a backed-up queue delivering second-old estimates at full rate looks healthy to the arrival
  watchdog). Such an estimate gets zero torque, not feedback on old data: :meth:`Watchdog.on_stale_estimate`
  enters ``zero_torque`` and does not count it as an arrival, so the way back is the watchdog's (a fresh
  estimate: ``no_compensation``, then ``normal`` after ``recovery_time``). It needs the sender's stamps
  on the receiver's clock (a live graph on the wall clock, or both on simulated time, where the age is
  about 0); ``max_age_s = 0`` disables it. When old estimates give way to a fresh one, the stamps step
  forward further than the receiving clock did: :class:`StampTimeline` takes that step as a catch-up,
  not a jump, when the new stamp is on the receiving clock (``admit(..., on_clock=True)``).
* :class:`Plausibility` -- ranges the estimates must lie in before they are used (angle, velocity,
  each friction parameter).

:class:`ThrottledLog` limits how often a repeating event (watchdog transitions) is logged, counting
what it held back. Times are integer nanoseconds of the caller's clock unless named ``*_s``.
"""
import math
from collections.abc import Sequence
from dataclasses import dataclass

from rukf_ros.settings import Setting, setting, validate_fields

from .stamps import DUPLICATE, OUT_OF_ORDER, USE, classify_step

STAGE_NORMAL = 'normal'
STAGE_NO_COMPENSATION = 'no_compensation'
STAGE_ZERO_TORQUE = 'zero_torque'
STAGES = (STAGE_NORMAL, STAGE_NO_COMPENSATION, STAGE_ZERO_TORQUE)   # in order of severity

STAMP_JUMP = 'stamp_jump'
IMPLAUSIBLE = 'implausible'

_NS = 1_000_000_000
#: The default stamp-jump threshold (s) of the controller's StampTimeline and the estimator's input rules (their
#: ``time_jump_threshold`` parameters): a step back up to it is a reordering, past it a jump.
TIME_JUMP_THRESHOLD = 0.1


# The constructor arguments of StampTimeline, EstimateAge and ThrottledLog, declared once here (the controller
# node's parameters of these names are these declarations; the classes validate with them).
#: :class:`StampTimeline`'s ``jump_threshold_s``.
JUMP_THRESHOLD = Setting('time_jump_threshold', TIME_JUMP_THRESHOLD, 'an estimate this much before the previous one '
                         'restarts the reference; a smaller step back is dropped', unit='s', positive=True,
                         maximum=1e6, runtime=True)
#: :class:`StampTimeline`'s ``confirmations``.
JUMP_CONFIRMATIONS = Setting('jump_confirmations', 3, 'consecutive estimates that must continue a stamp jump '
                             'before the reference restarts on it (the ones before are dropped)', minimum=1,
                             maximum=1000, runtime=True)
#: :class:`EstimateAge`'s ``max_age_s`` for the controller (the estimator's publish gate declares its own from it).
MAX_ESTIMATE_AGE = Setting('max_estimate_age', 0.003, 'an estimate stamped more than this before the node clock '
                           'is too old to act on: zero torque for it (needs the estimator\'s stamps on this node\'s '
                           'clock: wall clock in a live graph, /clock in lock-step); PD on older data oscillates past '
                           'the loop\'s delay margin (logged at start-up, 6.1 ms for the default gains); 0 = off',
                           unit='s', minimum=0.0, maximum=3600.0, runtime=True)
#: :class:`ThrottledLog`'s ``period_s`` (the controller's watchdog transitions).
WATCHDOG_LOG_PERIOD = Setting('watchdog_log_period', 5.0, 'at most one watchdog transition is logged per this '
                              'period (the others are counted on /diagnostics)', unit='wall s', minimum=0.0,
                              maximum=3600.0, runtime=True)


# -- stamps ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Admission:
    """:meth:`StampTimeline.admit`'s answer: ``verdict`` is :data:`USE` or the drop reason;
    ``reference_s`` the reference time of a used estimate (s since the timeline's origin);
    ``restarted`` whether this estimate started a new timeline."""

    verdict: str
    reference_s: float = 0.0
    restarted: bool = False

    @property
    def used(self) -> bool:
        """Whether the estimate was admitted (verdict :data:`USE`)."""
        return self.verdict == USE


class StampTimeline:
    """Admits state estimates by stamp and keeps the origin of the reference time.

    Args:
        jump_threshold_s: a step back up to this is a reordering (dropped, ``out_of_order``); past it,
            or a step forward larger by this than the receiving clock's step, is a jump
            (:data:`JUMP_THRESHOLD`).
        confirmations: consecutive estimates continuing a jump before it is adopted (1: at once).
            Until then they are dropped as ``stamp_jump``; an estimate continuing the current
            timeline cancels the jump (:data:`JUMP_CONFIRMATIONS`).

    The first estimate sets the origin (reference time 0). A first estimate that was not on the receiving
    clock (a stray: ``ros2 topic pub``'s 0, 2038) and that the next estimate does not continue gives way at
    once to that next one if it is on the clock: the reference starts at 0 on the real stamps (counted as a
    restart) instead of running from the stray's stamp. Stamps and arrival times are integer ns; stamps of
    the sender's clock, arrivals of the receiving node's.
    """

    def __init__(self, jump_threshold_s: float, confirmations: int = JUMP_CONFIRMATIONS.default):
        JUMP_THRESHOLD.validate(jump_threshold_s)
        JUMP_CONFIRMATIONS.validate(confirmations)
        self.threshold_ns = int(round(float(jump_threshold_s) * _NS))
        self.confirmations = int(confirmations)
        self.origin_ns: int | None = None
        self.last: tuple[int, int] | None = None          # (stamp, arrival) of the last used
        self._candidate: tuple[int, int, int] | None = None   # (stamp, arrival, count) of a jump
        self._doubtful_origin = False   # the origin is a lone estimate that was not on the receiving clock
        self.restarts = 0

    def configure(self, jump_threshold_s: float, confirmations: int) -> None:
        """Take a new jump threshold (s) and confirmation count, checked as in the constructor; the timeline is kept."""
        fresh = StampTimeline(jump_threshold_s, confirmations)
        self.threshold_ns, self.confirmations = fresh.threshold_ns, fresh.confirmations

    def _continues(self, previous: tuple[int, int], stamp: int, arrival: int) -> bool:
        """A step forward that is small, or not much larger than the receiving clock's step."""
        step = stamp - previous[0]
        return step > 0 and (step <= self.threshold_ns
                             or step - (arrival - previous[1]) <= self.threshold_ns)

    def admit(self, stamp_ns: int, arrival_ns: int, on_clock: bool = False) -> Admission:
        """``on_clock``: the caller vouches that the stamp agrees with the receiving clock
        (:meth:`EstimateAge.on_clock`); a step forward to such a stamp continues the timeline however
        large -- a stream catching up after a backlog (old estimates, then a fresh one), not a jump."""
        if self.last is None:
            self._doubtful_origin = not on_clock
            return self._start(stamp_ns, arrival_ns, restarted=False)
        continues = self._continues(self.last, stamp_ns, arrival_ns)
        verdict = classify_step(stamp_ns - self.last[0], self.threshold_ns, continues or on_clock)
        if verdict == DUPLICATE:
            return Admission(DUPLICATE)
        if self._doubtful_origin and on_clock and not continues:     # the first estimate was a stray
            self._doubtful_origin = False
            self.restarts += 1
            return self._start(stamp_ns, arrival_ns, restarted=True)
        if verdict == USE:
            self._candidate = None
            self._doubtful_origin = False
            self.last = (stamp_ns, arrival_ns)
            assert self.origin_ns is not None          # set with the first used estimate, as last is
            return Admission(USE, (stamp_ns - self.origin_ns) / _NS)
        if verdict == OUT_OF_ORDER:
            return Admission(OUT_OF_ORDER)
        candidate = self._candidate
        if candidate is not None and self._continues(candidate[:2], stamp_ns, arrival_ns):
            count = candidate[2] + 1
        else:
            count = 1
        if count >= self.confirmations:
            self.restarts += 1
            self._doubtful_origin = False         # confirmed by the estimates before it
            return self._start(stamp_ns, arrival_ns, restarted=True)
        self._candidate = (stamp_ns, arrival_ns, count)
        return Admission(STAMP_JUMP)

    def _start(self, stamp_ns: int, arrival_ns: int, restarted: bool) -> Admission:
        self.origin_ns = stamp_ns
        self.last = (stamp_ns, arrival_ns)
        self._candidate = None
        return Admission(USE, 0.0, restarted)


# -- staleness -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class WatchdogTimeouts:
    """``stale_timeout`` (s): age past which friction compensation stops; ``zero_torque_timeout``
    (s, >= stale_timeout): age past which the command is zero; ``recovery_time`` (s, >= 0): how long
    the estimates must stay fresh before compensation comes back (the controller node's parameters of
    the same names)."""

    stale_timeout: float = setting(0.05, 'estimate age past which friction compensation stops', unit='s',
                                   positive=True, maximum=3600.0, runtime=True)
    zero_torque_timeout: float = setting(0.2, 'estimate age past which the command is zero', unit='s',
                                         positive=True, maximum=3600.0, runtime=True)
    recovery_time: float = setting(0.2, 'after the watchdog dropped friction compensation, estimates must stay '
                                   'fresh this long on the node clock before it comes back', unit='s',
                                   minimum=0.0, maximum=3600.0, runtime=True)

    def __post_init__(self):
        validate_fields(self)
        if self.zero_torque_timeout < self.stale_timeout:       # the one rule between the fields
            raise ValueError(f'zero_torque_timeout: must be >= stale_timeout {self.stale_timeout:g} '
                             f'(got {self.zero_torque_timeout:g})')


Transition = tuple[str, str]


class Watchdog:
    """The stage from the arrival times of the used estimates, on the receiving clock.

    ``on_estimate(now)``: a used estimate arrived; ``check(now)``: no estimate, time passes. Both
    return the list of transitions ``(old, new)`` they made (often empty). The age is ``now`` minus the last
    arrival; a clock that went back (simulated time restarted) counts as a gap from then on.
    ``engaged[stage]`` counts the entries into each degraded stage.
    """

    def __init__(self, timeouts: WatchdogTimeouts):
        self.timeouts = timeouts
        self.stage = STAGE_NORMAL
        self.last_arrival_ns: int | None = None
        self.fresh_since_ns: int | None = None
        self.engaged: dict[str, int] = {STAGE_NO_COMPENSATION: 0, STAGE_ZERO_TORQUE: 0}
        self.clock_jumps_back = 0
        self.stale_estimates = 0

    def _rewind(self, now_ns: int) -> None:
        if self.last_arrival_ns is not None and now_ns < self.last_arrival_ns:
            self.clock_jumps_back += 1
            self.last_arrival_ns = self.fresh_since_ns = now_ns

    def age(self, now_ns: int) -> float:
        """Seconds since the last used estimate arrived (inf before the first)."""
        if self.last_arrival_ns is None:
            return math.inf
        return max(0, now_ns - self.last_arrival_ns) / _NS

    def stale(self, now_ns: int) -> bool:
        """Whether the last used estimate is older than ``stale_timeout`` at ``now_ns``."""
        return self.age(now_ns) > self.timeouts.stale_timeout

    def _by_age(self, age: float) -> str:
        if age > self.timeouts.zero_torque_timeout:
            return STAGE_ZERO_TORQUE
        if age > self.timeouts.stale_timeout:
            return STAGE_NO_COMPENSATION
        return STAGE_NORMAL

    def _move(self, stage: str) -> list[Transition]:
        if stage == self.stage:
            return []
        old, self.stage = self.stage, stage
        if stage != STAGE_NORMAL:
            self.engaged[stage] += 1
        return [(old, stage)]

    def check(self, now_ns: int) -> list[Transition]:
        """Degrade if the last estimate has grown too old by ``now_ns``; never recovers."""
        self._rewind(now_ns)
        if self.last_arrival_ns is None:
            return []
        by_age = self._by_age(self.age(now_ns))
        if STAGES.index(by_age) > STAGES.index(self.stage):
            return self._move(by_age)
        return []

    def on_estimate(self, now_ns: int) -> list[Transition]:
        """A used estimate arrived at ``now_ns``; afterwards ``stage`` is the stage for its command."""
        self._rewind(now_ns)
        moves: list[Transition] = []
        if self.last_arrival_ns is None or self.stale(now_ns) or self.fresh_since_ns is None:
            # the first, after a gap, or after a stale estimate
            moves += self.check(now_ns)                             # the gap counts first
            self.fresh_since_ns = now_ns
        self.last_arrival_ns = now_ns
        if self.stage == STAGE_ZERO_TORQUE:          # a fresh estimate: feedback on it again
            moves += self._move(STAGE_NO_COMPENSATION)
        if self.stage == STAGE_NO_COMPENSATION and \
                (now_ns - self.fresh_since_ns) / _NS >= self.timeouts.recovery_time:
            moves += self._move(STAGE_NORMAL)
        return moves

    def on_stale_estimate(self, now_ns: int) -> list[Transition]:
        """A used estimate arrived at ``now_ns`` but its stamp is too old (:class:`EstimateAge`): zero
        torque for it. It is not an arrival: the age since the last fresh estimate keeps growing."""
        self._rewind(now_ns)
        self.stale_estimates += 1
        self.fresh_since_ns = None        # the estimates must stay fresh for recovery_time from the next on
        return self._move(STAGE_ZERO_TORQUE)


class EstimateAge:
    """The stamp-age rule of the module docstring: ``stale(stamp_ns, now_ns)`` is True when the estimate
    was stamped more than ``max_age_s`` before ``now_ns`` (both on the receiving clock); ``max_age_s = 0``
    disables it. A stamp ahead of ``now_ns`` (clocks a little apart) is never stale. ``declaration``: the
    parameter that sets it (:data:`MAX_ESTIMATE_AGE`, or the estimator's ``max_publish_age``), whose range
    ``max_age_s`` is checked against and whose name the error on a bad value gives."""

    def __init__(self, max_age_s: float, declaration: Setting = MAX_ESTIMATE_AGE):
        declaration.validate(max_age_s)
        self.max_age_s = float(max_age_s)
        self.max_age_ns = int(round(self.max_age_s * _NS))

    def age(self, stamp_ns: int, now_ns: int) -> float:
        """Seconds from the stamp to ``now_ns`` (negative for a stamp ahead)."""
        return (now_ns - stamp_ns) / _NS

    def stale(self, stamp_ns: int, now_ns: int) -> bool:
        """Whether the estimate was stamped more than ``max_age_s`` before ``now_ns`` (never when disabled)."""
        return self.max_age_ns > 0 and now_ns - stamp_ns > self.max_age_ns

    def on_clock(self, stamp_ns: int, now_ns: int) -> bool:
        """Whether the stamp is within ``max_age_s`` of ``now_ns`` either way (never when disabled): the
        sender's stamps agree with the receiving clock (:meth:`StampTimeline.admit`)."""
        return self.max_age_ns > 0 and abs(now_ns - stamp_ns) <= self.max_age_ns


# -- plausibility ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Plausibility:
    """Ranges an estimate must lie in to be used (inclusive): ``|theta| <= max_angle`` (rad),
    ``|omega| <= max_velocity`` (rad/s), ``alpha_min[i] <= alpha_hat[i] <= alpha_max[i]`` (N m, N m,
    N m s/rad; 3 values each, kept as tuples of floats). The checks return a one-line reason, or None for a
    plausible value. The controller node's parameters of the same names."""

    max_angle: float = setting(1e4, 'estimates with a larger |theta| are dropped as implausible', unit='rad',
                               positive=True, maximum=1e12, runtime=True)
    max_velocity: float = setting(1e3, 'estimates with a larger |omega| are dropped as implausible', unit='rad/s',
                                  positive=True, maximum=1e9, runtime=True)
    alpha_min: Sequence[float] = setting(
        (-1.0, -1.0, -0.1), 'lowest plausible friction estimate [alpha0 (N m), alpha1 (N m), alpha2 (N m s/rad)]; '
        'one outside [alpha_min, alpha_max] is dropped', minimum=-1e3, maximum=1e3, runtime=True)
    alpha_max: Sequence[float] = setting((10.0, 10.0, 1.0), 'highest plausible friction estimate (as alpha_min)',
                                         minimum=-1e3, maximum=1e3, runtime=True)

    def __post_init__(self):
        validate_fields(self)
        low, high = tuple(map(float, self.alpha_min)), tuple(map(float, self.alpha_max))
        if any(a > b for a, b in zip(low, high)):                # the one rule between the fields
            raise ValueError(f'alpha_min: must be <= alpha_max element by element (got {list(low)} > {list(high)})')
        object.__setattr__(self, 'alpha_min', low)
        object.__setattr__(self, 'alpha_max', high)

    def state(self, theta: float, omega: float) -> str | None:
        """Why ``theta`` (rad) and ``omega`` (rad/s) are implausible, or None."""
        if not abs(theta) <= self.max_angle:
            return f'angle {theta:g} rad outside +-{self.max_angle:g}'
        if not abs(omega) <= self.max_velocity:
            return f'velocity {omega:g} rad/s outside +-{self.max_velocity:g}'
        return None

    def friction(self, alpha: Sequence[float]) -> str | None:
        """Why the friction estimate ``alpha`` (3 values) is implausible, or None."""
        for i, (value, low, high) in enumerate(zip(alpha, self.alpha_min, self.alpha_max)):
            if not low <= value <= high:
                return f'alpha{i} = {value:g} outside [{low:g}, {high:g}]'
        return None


# -- logging -------------------------------------------------------------------------------------

class ThrottledLog:
    """At most one line per ``period_s``: ``note(text, now_s)`` returns the line to log (mentioning
    how many were held back since the last one) or None; ``held_back`` counts all held back. ``period_s`` is
    checked against :data:`WATCHDOG_LOG_PERIOD` (the watchdog's transitions are what it throttles)."""

    def __init__(self, period_s: float):
        WATCHDOG_LOG_PERIOD.validate(period_s)
        self.period_s = float(period_s)
        self._last_s: float | None = None
        self._pending = 0
        self.held_back = 0

    def note(self, text: str, now_s: float) -> str | None:
        """The line to log for ``text`` at ``now_s`` (s), or None when it is held back."""
        if self._last_s is not None and now_s - self._last_s < self.period_s:
            self._pending += 1
            self.held_back += 1
            return None
        if self._pending and self._last_s is not None:     # (held back only after a line)
            text += f' ({self._pending} similar held back in the last {now_s - self._last_s:.1f} s)'
        self._last_s, self._pending = now_s, 0
        return text
