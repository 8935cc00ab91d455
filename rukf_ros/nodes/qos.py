"""QoS profiles of the rukf_ros graph, chosen on purpose (docs/ros_interface.md).

Data topics (encoder, true state, torque command, estimates, reference): RELIABLE, VOLATILE,
KEEP_LAST depth 1000. Reliable because the estimator must see every encoder sample and the lock-step
simulation waits for every torque command. The depth is what a reliable writer keeps for a reader
that has not acknowledged yet: 1000 samples = 1 s at 1 kHz, so a subscriber starved of CPU for up to
a second (a recorder on a loaded 2-core machine) still gets everything; with depth 100 such stalls
lost samples. VOLATILE: a late joiner has no use for old samples. A recorder must subscribe RELIABLE
(a BEST_EFFORT subscription also matches, but may drop), VOLATILE, and keep up on average.

``/clock``: RELIABLE, KEEP_LAST 100. rclpy's time source subscribes BEST_EFFORT depth 1, which matches
a reliable publisher and only needs the newest time; the depth is for a recorder, which wants every
tick (with 10, a recorder stalled on a loaded machine lost 2 of 20000 ticks).

``/diagnostics``: RELIABLE, KEEP_LAST 10, like the diagnostic_aggregator expects.

Robot inputs (the estimator's ``input_qos: best_effort``): BEST_EFFORT, VOLATILE, KEEP_LAST 1000. A robot
driver often publishes ``/joint_states`` BEST_EFFORT (the sensor-data convention); a RELIABLE subscription
does not match such a publisher at all, a BEST_EFFORT one matches RELIABLE and BEST_EFFORT publishers alike.
The depth is DATA_QOS's: a stalled estimator still finds the last second of samples. ``qos_overrides`` (rclpy's
QoSOverridingOptions: reliability, history, depth) refine it per topic.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DATA_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
)

CLOCK_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
)

DIAGNOSTICS_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
)

BEST_EFFORT_INPUT_QOS = QoSProfile(
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
)

#: The profiles by name (the endpoint tables of the nodes refer to them so).
PROFILES = {'DATA_QOS': DATA_QOS, 'CLOCK_QOS': CLOCK_QOS, 'DIAGNOSTICS_QOS': DIAGNOSTICS_QOS,
            'BEST_EFFORT_INPUT_QOS': BEST_EFFORT_INPUT_QOS}


def fresh(profile: QoSProfile) -> QoSProfile:
    """A copy of ``profile``: rclpy's QoS overriding writes the overrides into the profile it is given."""
    return QoSProfile(reliability=profile.reliability, durability=profile.durability, history=profile.history,
                      depth=profile.depth)


def describe(profile: QoSProfile) -> str:
    """``RELIABLE, VOLATILE, KEEP_LAST 1000``."""
    history = profile.history.name
    if profile.history == HistoryPolicy.KEEP_LAST:
        history += f' {profile.depth}'
    return f'{profile.reliability.name}, {profile.durability.name}, {history}'
