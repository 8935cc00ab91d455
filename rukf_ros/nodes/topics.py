"""Default topic names of the rukf_ros graph (docs/ros_interface.md); remap them with ``-r``.

The names are written here as they resolve in the root namespace (``/motor/encoder``), which is how the
tables, the stats lines and the docs refer to them; the nodes create the graph's own topics *relative*
(:func:`relative`: ``motor/encoder``), so ``__ns:=/robot2`` moves a whole estimator-controller pair to
``/robot2/...`` and ``-r`` remaps work as usual. ``/clock`` and ``/diagnostics`` stay absolute, as in every
ROS graph (one clock, one diagnostics stream, told apart by the fully qualified node name in each status).

Each node class lists the endpoints it creates as :class:`Endpoint` rows (``PUBLISHES``,
``SUBSCRIBES``); docs/ros_interface.md is generated from them and a test compares them with the
publishers and subscriptions of the running nodes.
"""
from dataclasses import dataclass

ENCODER = '/motor/encoder'
TRUE_STATE = '/motor/true_state'
TORQUE_COMMAND = '/motor/torque_command'
STATE_ESTIMATE = '/rukf/state_estimate'
FRICTION_PARAMETERS = '/rukf/friction_parameters'
SMOOTHED_WINDOW = '/rukf/smoothed_window'
REFERENCE = '/controller/reference'
DIAGNOSTICS = '/diagnostics'
CLOCK = '/clock'

#: Topics that stay absolute whatever the namespace.
GLOBAL = (DIAGNOSTICS, CLOCK)


def relative(topic: str) -> str:
    """The name a node creates ``topic`` with: relative to its namespace, except the GLOBAL ones."""
    return topic if topic in GLOBAL else topic.lstrip('/')


#: What a recording of the closed loop holds by default.
RECORDED = (ENCODER, TRUE_STATE, TORQUE_COMMAND, STATE_ESTIMATE, FRICTION_PARAMETERS, REFERENCE,
            DIAGNOSTICS, CLOCK)

JOINT_STATE = 'sensor_msgs/msg/JointState'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'


@dataclass(frozen=True)
class Endpoint:
    """A topic a node publishes or subscribes: name, message type, QoS (a profile name of
    :mod:`rukf_ros.nodes.qos`), when it exists (empty: always) and what it carries."""

    topic: str
    type: str
    qos: str
    content: str
    when: str = ''


DIAGNOSTICS_ENDPOINT = Endpoint(DIAGNOSTICS, DIAGNOSTIC_ARRAY, 'DIAGNOSTICS_QOS',
                                'one DiagnosticStatus "rukf_ros: <fully qualified node name>" every '
                                'diagnostics_period')
