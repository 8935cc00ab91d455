"""The prologue every rukf_ros node shares, written once: parameters from one table, the refusal of
unknown ones, ``/diagnostics`` with its period, and the start-up line.

A node subclasses :class:`RukfNode` and states, as class attributes,

* ``NODE_NAME``;
* ``PARAMETERS``: its :class:`~rukf_ros.nodes.parameters.ParameterSpec` table (declared with
  descriptors; :data:`~rukf_ros.nodes.diagnostics.PERIOD_PARAMETER` in it turns ``/diagnostics`` on);
* ``PUBLISHES`` / ``SUBSCRIBES``: the :class:`~rukf_ros.nodes.topics.Endpoint` rows it creates
  (docs/ros_interface.md is generated from these tables; a test holds them to the running node);

and overrides what it needs of :meth:`RukfNode.cross_check` (combinations of values),
:meth:`RukfNode.apply_parameters` (accepted runtime changes), :meth:`RukfNode._report` (the
diagnostic status), :meth:`RukfNode.diagnostics_stamp` and :meth:`RukfNode.startup_summary`.
After ``super().__init__()`` the values are in ``self.params`` (kept current at runtime).
"""
from collections.abc import Mapping, Sequence

from rukf_ros.nodes import diagnostics, topics
from rukf_ros.nodes.diagnostics import DiagnosticsPublisher, StatusReport
from rukf_ros.nodes.parameters import ParameterSpec, declare_validated, refuse_unknown
from rukf_ros.nodes.runtime import GraphNode
from rukf_ros.nodes.topics import Endpoint


class RukfNode(GraphNode):
    """Base of the rukf_ros nodes (see the module docstring)."""

    NODE_NAME = ''
    PARAMETERS: tuple[ParameterSpec, ...] = ()
    PUBLISHES: tuple[Endpoint, ...] = ()
    SUBSCRIBES: tuple[Endpoint, ...] = ()
    #: The node creates (some of) its endpoints with rclpy's QoSOverridingOptions and reports the
    #: ``qos_overrides`` that matched none of them itself (:meth:`warn_ignored`).
    HONOURS_QOS_OVERRIDES = False
    #: Create the graph's topics relative to the node's namespace (:func:`rukf_ros.nodes.topics.relative`);
    #: the recorder records the names it is given, as given.
    RELATIVE_TOPICS = True

    def __init__(self, *, context=None, parameter_overrides=None, cli_args=None):
        super().__init__(self.NODE_NAME, context=context, parameter_overrides=parameter_overrides,
                         cli_args=cli_args)
        self.params = declare_validated(self, self.PARAMETERS, cross_check=self.cross_check,
                                        apply=self._parameters_changed)
        self.ignored_parameters = refuse_unknown(self)
        if self.ignored_parameters and not self.HONOURS_QOS_OVERRIDES:
            self.warn_ignored(self.ignored_parameters)
        self.diagnostics: DiagnosticsPublisher | None = None
        if self.has_diagnostics():
            self.diagnostics = DiagnosticsPublisher(self, self._report, self.params['diagnostics_period'],
                                                    self._count_diagnostics, stamp=self.diagnostics_stamp)

    def warn_ignored(self, names: Sequence[str]) -> None:
        """One warning naming the given start-up parameters this node accepted but does not use."""
        if names:
            self.get_logger().warning(f'ignored: {", ".join(sorted(names))} (no endpoint of this node takes '
                                      'these QoS overrides; see docs/ros_interface.md)')

    @classmethod
    def has_diagnostics(cls) -> bool:
        return any(spec.name == diagnostics.PERIOD_PARAMETER.name for spec in cls.PARAMETERS)

    @classmethod
    def publishes(cls) -> tuple[Endpoint, ...]:
        """``PUBLISHES`` and, with diagnostics, ``/diagnostics``."""
        return cls.PUBLISHES + ((topics.DIAGNOSTICS_ENDPOINT,) if cls.has_diagnostics() else ())

    # -- hooks --------------------------------------------------------------------------------
    @staticmethod
    def cross_check(values: Mapping[str, object]) -> str | None:
        """Why this combination of values is not allowed (naming the parameters), or None."""
        return None

    def apply_parameters(self, changed: dict[str, object]) -> None:
        """Runtime changes that passed the checks (``self.params`` already holds them)."""

    def _report(self) -> StatusReport:
        return diagnostics.OK, 'running', {}

    def diagnostics_stamp(self) -> int:
        """The ``/diagnostics`` header stamp (ns): the node clock."""
        return self.get_clock().now().nanoseconds

    def startup_summary(self) -> str:
        """The INFO line logged once the node is built: what it runs, on which topics and clock."""
        return f'{self._topic_summary()}; clock: {self.clock_summary()}'

    # -- topics -------------------------------------------------------------------------------
    def graph_topic(self, topic: str) -> str:
        """The name this node creates ``topic`` with (relative unless a global topic)."""
        return topics.relative(topic) if self.RELATIVE_TOPICS else topic

    def resolved(self, topic: str) -> str:
        """``topic`` as this node's endpoint resolves it: namespace and remaps applied (``/joint_states``)."""
        return self.resolve_topic_name(self.graph_topic(topic))

    def create_publisher(self, msg_type, topic, qos_profile, **kwargs):
        return super().create_publisher(msg_type, self.graph_topic(topic), qos_profile, **kwargs)

    def create_subscription(self, msg_type, topic, callback, qos_profile, **kwargs):
        return super().create_subscription(msg_type, self.graph_topic(topic), callback, qos_profile, **kwargs)

    # -- shared -------------------------------------------------------------------------------
    def clock_summary(self) -> str:
        if self.get_parameter('use_sim_time').value:
            return 'simulated time (/clock)'
        return 'wall time'

    def _topic_summary(self, subscribed: Sequence[str] = (), published: Sequence[str] = ()) -> str:
        subscribed = list(subscribed) or [s.topic_name for s in self.subscriptions
                                          if s.topic_name != topics.CLOCK]
        published = list(published) or [p.topic_name for p in self.publishers
                                        if p.topic_name not in ('/rosout', '/parameter_events')]
        return (f'subscribes {", ".join(subscribed) or "nothing"}; '
                f'publishes {", ".join(published) or "nothing"}')

    def _parameters_changed(self, changed: dict[str, object]) -> None:
        if self.diagnostics is not None and 'diagnostics_period' in changed:
            self.diagnostics.set_period(changed['diagnostics_period'])
        self.apply_parameters(changed)

    def _count_diagnostics(self) -> None:
        self.counters.published[topics.DIAGNOSTICS] += 1
