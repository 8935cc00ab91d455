"""Declared, described and validated node parameters.

Each node lists its parameters as :class:`ParameterSpec` rows: the ROS-free declaration
:class:`rukf_ros.settings.Setting` (the core's configuration dataclasses declare their fields as the
same type; :func:`specs_from_settings` turns them into rows). :func:`descriptor` is the ROS side of
one; :func:`declare_validated` declares them with ROS descriptors (description, range, read-only
unless marked ``runtime``), checks the values given at start-up (``--params-file``/``-p``) and raises
:class:`ParameterError` with one line naming the parameter if one is invalid. It then guards runtime
``set_parameters``: a request with an invalid value, or one that changes a start-up-only parameter, is
rejected with a reason naming the parameter; an accepted request is handed to the node's ``apply`` callback.

Conventions (docs/ros_interface.md):

* Ranges are inclusive, as ROS's ``FloatingPointRange``/``IntegerRange`` are. A strictly positive
  float (``positive=True``) has the range ``[5e-324, max]``: 5e-324 is the smallest positive double,
  so "at least 5e-324" is exactly "greater than 0"; the descriptor's ``additional_constraints``
  says ``> 0`` in words. An end without a bound is ``-inf``/``inf``.
* An integer is accepted where a float is meant (``J:=1``, ``alpha:=[1, 0, 0]``), at start-up and at
  runtime: it is converted before rclpy checks the type, and the parameter stays a double.
* An empty list default is declared as a string array *with* the value ``[]`` (without a value rclpy
  answers ``get_parameters`` -- ``ros2 param get/dump`` -- with nothing for the whole request).
* :func:`refuse_unknown` refuses a parameter given at start-up that the node does not declare.
"""
import difflib
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from rukf_ros.settings import Setting, declarations

#: The smallest positive double: the inclusive lower end of a strictly positive range.
POSITIVE_FLOOR = math.ulp(0.0)


class ParameterError(ValueError):
    """An invalid parameter value; the message names the parameter."""


#: A node parameter is declared as a :class:`rukf_ros.settings.Setting` (ROS-free: name,
#: default, unit, description, range); this is the name the node modules use for it.
ParameterSpec = Setting


def descriptor(spec: Setting) -> ParameterDescriptor:
    """The ROS descriptor of ``spec``: description (unit and choices included), read-only unless
    ``runtime``, the range as ``FloatingPointRange``/``IntegerRange`` (a strictly positive float from
    :data:`POSITIVE_FLOOR`) and in words in ``additional_constraints``."""
    text = spec.text
    if spec.choices:
        text += f' (one of: {", ".join(spec.choices)})'
    result = ParameterDescriptor(name=spec.name, description=text, read_only=not spec.runtime)
    has_range = spec.minimum is not None or spec.maximum is not None or spec.positive
    low = -math.inf if spec.minimum is None else float(spec.minimum)
    if spec.positive and low <= 0.0:
        low = POSITIVE_FLOOR if spec.is_float else 1
    high = math.inf if spec.maximum is None else float(spec.maximum)
    if has_range and isinstance(spec.default, bool):
        raise TypeError(f'{spec.name}: a bool parameter has no range')
    if has_range and isinstance(spec.default, int):
        result.integer_range = [IntegerRange(from_value=int(max(low, -2**63)),
                                             to_value=int(min(high, 2**63 - 1)), step=1)]
    elif has_range and isinstance(spec.default, float):
        result.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    if has_range:
        result.additional_constraints = spec.range_text()
    return result


def _plain(value: Any) -> Any:
    """ROS array parameters come back as array.array; nodes want plain lists."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value


CrossCheck = Callable[[Mapping[str, Any]], str | None]
Apply = Callable[[dict[str, Any]], None]


def _as_float(parameter: Parameter) -> Parameter:
    """``parameter`` with an integer (array) value as a double (array); anything else unchanged."""
    if parameter.type_ == Parameter.Type.INTEGER:
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(parameter.value))
    if parameter.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(parameter.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in parameter.value])
    return parameter


def start_up_overrides(node: Node) -> dict[str, Parameter]:
    """The parameters given to ``node`` at start-up (``--params-file``, ``-p``, the constructor's
    ``parameter_overrides``) by name. rclpy keeps them in ``Node._parameter_overrides`` and offers
    no public accessor; the tests of :func:`declare_validated` and :func:`refuse_unknown` fail if
    that changes."""
    return node._parameter_overrides


def _declare_empty_list(node: Node, spec: ParameterSpec) -> Parameter:
    """Declare a string-array parameter whose default is ``[]`` with that value (not NOT_SET).

    rclpy infers no type from ``[]`` (it would say BYTE_ARRAY), so the parameter is declared by type,
    given ``[]`` unless a non-empty list was passed (``topics:=[]`` arrives NOT_SET, like no value),
    and only then made read-only."""
    declared = descriptor(spec)
    declared.type = Parameter.Type.STRING_ARRAY.value
    writable = ParameterDescriptor(name=spec.name, description=declared.description,
                                   read_only=False)
    parameter = node.declare_parameter(spec.name, Parameter.Type.STRING_ARRAY, writable)
    if parameter.type_ == Parameter.Type.NOT_SET:
        result, = node.set_parameters([Parameter(spec.name, Parameter.Type.STRING_ARRAY, [])])
        if not result.successful:
            raise ParameterError(f"invalid parameter '{spec.name}': {result.reason}")
    node.set_descriptor(spec.name, declared)
    return node.get_parameter(spec.name)


def declare_validated(node: Node, specs: Iterable[ParameterSpec], *,
                      cross_check: CrossCheck | None = None,
                      apply: Apply | None = None) -> dict[str, Any]:
    """Declare ``specs`` on ``node``; return the start-up values as a plain dict.

    ``cross_check(values)`` judges combinations (e.g. one timeout below another) and returns a reason
    (naming the parameters) or None. ``apply(changed)`` receives the runtime changes that passed.
    Raises :class:`ParameterError` (one line, naming the parameter) on an invalid start-up value.
    The returned dict stays current: accepted runtime changes are written into it.
    """
    specs = {spec.name: spec for spec in specs}
    given = start_up_overrides(node)
    values: dict[str, Any] = {}
    for spec in specs.values():
        if spec.is_float and spec.name in given:     # J:=1 means 1.0
            given[spec.name] = _as_float(given[spec.name])
        try:
            if spec.is_empty_list:
                parameter = _declare_empty_list(node, spec)
            else:
                parameter = node.declare_parameter(spec.name, spec.default, descriptor(spec))
        except ParameterError:
            raise
        except Exception as exc:  # rclpy raises several exception types here; all mean "invalid"
            raise ParameterError(f"invalid parameter '{spec.name}': {_one_line(exc)}") from None
        value = _plain(parameter.value)
        reason = spec.check(value)
        if reason:
            raise ParameterError(f"invalid parameter '{spec.name}': {reason}")
        values[spec.name] = value
    if cross_check is not None:
        reason = cross_check(values)
        if reason:
            raise ParameterError(f'invalid parameters: {reason}')

    def before_set(parameters: Sequence[Parameter]) -> list[Parameter]:
        # `ros2 param set /node J 1`: an integer where a float is meant, as at start-up.
        return [_as_float(p) if p.name in specs and specs[p.name].is_float else p
                for p in parameters]

    def on_set(parameters: Sequence[Parameter]) -> SetParametersResult:
        proposed = dict(values)
        for parameter in parameters:
            spec = specs.get(parameter.name)
            if spec is None:
                continue  # rclpy's own (use_sim_time, ...): not ours to judge
            if not spec.runtime:
                return SetParametersResult(
                    successful=False, reason=f"'{spec.name}' is fixed at start-up (restart the node)")
            reason = spec.check(_plain(parameter.value))
            if reason:
                return SetParametersResult(successful=False, reason=f"'{spec.name}': {reason}")
            proposed[spec.name] = _plain(parameter.value)
        if cross_check is not None:
            reason = cross_check(proposed)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def after_set(parameters: Sequence[Parameter]) -> None:
        changed = {p.name: _plain(p.value) for p in parameters if p.name in specs}
        values.update(changed)
        if changed and apply is not None:
            apply(changed)

    node.add_pre_set_parameters_callback(before_set)
    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(after_set)
    return values


#: Parameters a node may be given without declaring them: rclpy's QoS overrides
#: (``qos_overrides./topic.publisher.depth``), which apply only to endpoints created with
#: QoS-overriding options (rukf_estimator's inputs); a node reports those that match none of its endpoints.
IGNORED_PREFIXES = ('qos_overrides.',)


def refuse_unknown(node: Node) -> list[str]:
    """Raise :class:`ParameterError` if ``node`` was given a parameter at start-up that it has not
    declared (a misspelling would otherwise leave the default running without a word); the message
    names it and the closest declared one. Call it after declaring. rclpy's own parameters
    (``use_sim_time``, ``start_type_description_service``) are declared by rclpy and so known.
    Returns the given names that are accepted and ignored (:data:`IGNORED_PREFIXES`)."""
    known = [name for name in node.list_parameters([], 0).names]
    ignored, unknown = [], []
    for name in start_up_overrides(node):
        if node.has_parameter(name):
            continue
        (ignored if name.startswith(IGNORED_PREFIXES) else unknown).append(name)
    if unknown:
        name = sorted(unknown)[0]
        closest = max(known, key=lambda k: difflib.SequenceMatcher(None, name.lower(), k.lower()).ratio())
        more = f' (and {len(unknown) - 1} more: {", ".join(sorted(unknown)[1:])})' if len(unknown) > 1 else ''
        raise ParameterError(f"unknown parameter '{name}' (closest known: '{closest}'){more}")
    return ignored


def _one_line(exc: BaseException) -> str:
    return ' '.join(str(exc).split()) or type(exc).__name__


def specs_from_settings(cls) -> tuple:
    """One parameter per field of the configuration dataclass ``cls``: its
    :func:`rukf_ros.settings.declarations` (a new field becomes a parameter by itself)."""
    return declarations(cls)
