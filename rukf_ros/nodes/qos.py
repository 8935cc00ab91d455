"""QoS profiles of the rukf_ros graph, chosen on purpose (docs/ros_interface.md).

Data topics (encoder, true state, torque command, estimates, reference): RELIABLE, VOLATILE,
KEEP_LAST depth 10000. Reliable because the estimator must see every encoder sample and the lock-step
simulation waits for every torque command. The depth is what a reliable writer keeps for a reader
that has not acknowledged yet (and the recorder's subscription is as deep): 10000 samples = 10 s at
1 kHz, what a recorder in a process of its own may fall behind a lock-step loop that runs faster than
it for a while (the whole loop in one process, a loaded 2-core machine). With 1000 a 10 s
``--compose all`` lock-step run lost 11149 messages to the recorder and the runner's monitor, 0 with
10000. A buffer, not flow control: a recorder slower than the loop for longer than that still loses.
VOLATILE: a late joiner has no use for old samples. A recorder must subscribe RELIABLE (a BEST_EFFORT
subscription also matches, but may drop), VOLATILE, and keep up on average.

``/clock``: RELIABLE, KEEP_LAST 10000, as deep as the data for the same reason. rclpy's time source
subscribes BEST_EFFORT depth 1, which matches a reliable publisher and only needs the newest time; the
depth is for a recorder, which wants every tick (with 100, a 3 s lock-step run's recorder lost 554 of
3000 ticks).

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
    depth=10000,
)

CLOCK_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
    depth=10000,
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
