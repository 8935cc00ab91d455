"""The one classification of a stamp step that both stamp-rule engines share.

A stream's next stamp is compared with its last one: the same stamp again is a duplicate, a small step back
a reordering, a step forward the stream may take (each engine says which forward steps those are) the next
sample; anything else is a jump, which each engine settles by its own policy:
:class:`~rukf_ros.motor_estimator.stamp_rules.StampRules` (the estimator's inputs) holds one suspect sample
until the next decides it, :class:`~rukf_ros.control.supervisor.StampTimeline` (the controller's estimates)
adopts a jump once enough estimates continue it. Stamps are integer ns.
"""

#: A stamp the stream takes as its next sample.
USE = 'use'
#: The verdicts that drop a sample (also the reasons the engines count and report).
DUPLICATE = 'duplicate_stamp'
OUT_OF_ORDER = 'out_of_order'


def classify_step(step_ns: int, back_ns: float, forward_ok: bool) -> str | None:
    """The verdict on a stamp ``step_ns`` after the stream's last one: :data:`USE` for a step forward the caller
    accepts (``forward_ok``), :data:`DUPLICATE` for 0, :data:`OUT_OF_ORDER` for a step back of at most
    ``back_ns``; None for a jump (a larger step back, or a step forward the caller does not accept)."""
    if step_ns > 0 and forward_ok:
        return USE
    if step_ns == 0:
        return DUPLICATE
    if step_ns < 0 and -step_ns <= back_ns:
        return OUT_OF_ORDER
    return None
