"""The stamp part of the estimator's input rules (the table in :mod:`rukf_ros.motor_estimator.input_rules`):
integer ns stamps classed against the stream's last stamp, suspect stamps held until the next sample
decides them. No filter: ``rukf-bag play --lock-step`` runs it alone to know which samples the estimator
answers and which command it pairs with the next one.

Missed samples are counted against the stream's sample interval: a fixed ``period``, or (``period`` None) the
interval learned from the stream itself, the (lower) median of its last :data:`INTERVAL_STEPS` forward steps
(a robot publishes /joint_states at 100-1000 Hz, often with jitter; the median is unmoved by jitter and by a
minority of lost samples). The first step of a stream counts nothing missed (there is no interval yet).
"""
from collections import deque

from rukf_ros.control.stamps import USE, classify_step

#: Forward steps the learned interval is the median of.
INTERVAL_STEPS = 64

# Actions of StampRules.offer (USE is the shared classification's, rukf_ros.control.stamps).
DROP, RESET = 'drop', 'reset'
#: Default of ``max_gap`` (s, the estimator's parameter): the longest gap bridged by prediction.
MAX_GAP = 30.0
__all__ = ['DROP', 'INTERVAL_STEPS', 'MAX_GAP', 'RESET', 'USE', 'StampRules']


class StampRules:
    """The stamp classes of the module docstring, on integer ns stamps; nothing else (no filter).

    :meth:`offer` returns the actions a sample causes, in order: ``(USE, stamp, payload, missed)``,
    ``(DROP, payload, reason)``, ``(RESET, cause, stamps)`` (``stamps``: the samples the new timeline
    starts with). ``last`` is the stream's last stamp, ``held`` the held ``(stamp, payload)`` or None.
    """

    def __init__(self, time_jump_threshold: float, max_gap: float, period: float | None = None):
        self._steps: deque = deque(maxlen=INTERVAL_STEPS)
        self._learned_ns: float | None = None
        self.configure(time_jump_threshold, max_gap, period)
        self.last: int | None = None
        self.held: tuple | None = None

    def configure(self, time_jump_threshold: float, max_gap: float, period: float | None = None) -> None:
        """``period`` (s): the stream's sample interval, or None (or 0) to learn it from the stream."""
        self._back_ns = time_jump_threshold * 1e9
        self._gap_ns = max_gap * 1e9
        self._period_ns = period * 1e9 if period else None

    @property
    def interval(self) -> float | None:
        """The sample interval missed samples are counted against (s): the fixed one, the learned one, or
        None before the stream's first step."""
        ns = self._period_ns if self._period_ns is not None else self._learned_ns
        return None if ns is None else ns * 1e-9

    def _learn(self, step: int) -> None:
        steps = self._steps
        steps.append(step)
        ordered = sorted(steps)
        self._learned_ns = float(ordered[(len(ordered) - 1) // 2])

    def _missed(self, step: int) -> int:
        period = self._period_ns if self._period_ns is not None else self._learned_ns
        self._learn(step)
        if period is None:
            return 0
        return max(0, round(step / period) - 1) if step > 1.5 * period else 0

    def _reason(self, step: int) -> str | None:
        """None for a next sample, 'suspect' (a jump: held until the next sample decides), or the drop reason."""
        verdict = classify_step(step, self._back_ns, step <= self._gap_ns)
        if verdict is USE:
            return None
        return 'suspect' if verdict is None else verdict

    def offer(self, stamp: int, payload=None) -> list:
        """The actions (class docstring) the sample stamped ``stamp`` (ns) causes, in order."""
        last = self.last
        if last is None:
            self.last = stamp
            return [(USE, stamp, payload, 0)]
        step = stamp - last
        reason = self._reason(step)
        held = self.held
        if held is None:
            if reason is None:
                self.last = stamp
                return [(USE, stamp, payload, self._missed(step))]
            if reason == 'suspect':
                self.held = (stamp, payload)
                return []
            return [(DROP, payload, reason)]
        held_stamp, held_payload = held
        if reason is None:                       # the stream goes on: the held stamp was a stray
            self.held = None
            self.last = stamp
            return [(DROP, held_payload, 'stamp_outlier'), (USE, stamp, payload, self._missed(step))]
        held_step = stamp - held_stamp
        held_reason = self._reason(held_step)
        if held_reason is None:                  # confirmed: a new timeline from the held sample on
            self.held = None
            self.last = stamp
            cause = 'time_jump' if held_stamp < last else 'gap'
            return [(RESET, cause, (held_stamp, stamp)), (USE, held_stamp, held_payload, 0),
                    (USE, stamp, payload, self._missed(held_step))]
        if reason != 'suspect':
            return [(DROP, payload, reason)]
        if held_reason != 'suspect':
            return [(DROP, payload, held_reason)]
        self.held = (stamp, payload)             # far from both: the older stray goes
        return [(DROP, held_payload, 'stamp_outlier')]
