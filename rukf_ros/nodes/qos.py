"""QoS profiles of the rukf_ros graph, chosen on purpose (docs/architecture.md).

Data topics (encoder, true state, torque command, estimates, reference): RELIABLE, VOLATILE,
KEEP_LAST depth 100. Reliable because the estimator must see every encoder sample and the lock-step
simulation waits for every torque command; depth 100 absorbs 100 ms of 1 kHz traffic while a
subscriber is busy, so a short stall loses nothing. VOLATILE: a late joiner has no use for old
samples. A recorder must subscribe RELIABLE (a BEST_EFFORT subscription also matches, but may drop),
VOLATILE, depth >= 100 to record without loss.

``/clock``: RELIABLE, KEEP_LAST 10. rclpy's time source subscribes BEST_EFFORT depth 1, which matches
a reliable publisher; only the newest time matters.

``/diagnostics``: RELIABLE, KEEP_LAST 10, like the diagnostic_aggregator expects.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DATA_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
)

CLOCK_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
)

DIAGNOSTICS_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
)
