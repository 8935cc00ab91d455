"""Declared, described and validated node parameters.

Each node lists its parameters as :class:`ParameterSpec` rows. :func:`declare_validated` declares
them with ROS descriptors (description, range, read-only unless marked ``runtime``), checks the
values given at start-up (``--params-file``/``-p``) and raises :class:`ParameterError` with one line
naming the parameter if one is invalid. It then guards runtime ``set_parameters``: a request with an
invalid value, or one that changes a start-up-only parameter, is rejected with a reason naming the
parameter; an accepted request is handed to the node's ``apply`` callback.
"""
import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, Iterable, Mapping, Optional, Sequence

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

#: ROS ranges need both ends; this stands for "no upper bound".
UNBOUNDED = 1e300


class ParameterError(ValueError):
    """An invalid parameter value; the message names the parameter."""


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: default (which fixes the ROS type), meaning, allowed values.

    ``minimum``/``maximum`` become the descriptor's range (inclusive). ``positive`` additionally
    excludes zero. ``choices`` restricts a string. ``length`` fixes the size of an array.
    ``runtime`` marks a change that is safe while running (gains, noise levels); everything else is
    read-only after start-up.
    """

    name: str
    default: Any
    description: str
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    positive: bool = False
    choices: Sequence[str] = ()
    length: Optional[int] = None
    runtime: bool = False

    def descriptor(self) -> ParameterDescriptor:
        text = self.description
        if self.choices:
            text += f' (one of: {", ".join(self.choices)})'
        descriptor = ParameterDescriptor(name=self.name, description=text,
                                         read_only=not self.runtime)
        has_range = self.minimum is not None or self.maximum is not None
        low = -UNBOUNDED if self.minimum is None else self.minimum
        high = UNBOUNDED if self.maximum is None else self.maximum
        if has_range and isinstance(self.default, bool):
            raise TypeError(f'{self.name}: a bool parameter has no range')
        if has_range and isinstance(self.default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(max(low, -2**62)),
                                                     to_value=int(min(high, 2**62)), step=1)]
        elif has_range and isinstance(self.default, float):
            descriptor.floating_point_range = [FloatingPointRange(from_value=float(low),
                                                                  to_value=float(high), step=0.0)]
        if self.minimum is not None or self.maximum is not None:
            descriptor.additional_constraints = _range_text(self)
        return descriptor

    def check(self, value: Any) -> Optional[str]:
        """Why ``value`` is not allowed, or None if it is."""
        expected = type(self.default)
        if expected is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(self.default, (list, tuple)):
            if not isinstance(value, (list, tuple)) and not hasattr(value, 'tolist'):
                return f'expected a list, got {value!r}'
            items = list(value)
            if self.length is not None and len(items) != self.length:
                return f'expected {self.length} values, got {len(items)}'
            numbers = [v for v in items if isinstance(v, (int, float)) and not isinstance(v, bool)]
            for v in numbers:
                reason = self._check_number(float(v))
                if reason:
                    return reason
            return None
        if expected is bool:
            return None if isinstance(value, bool) else f'expected a bool, got {value!r}'
        if expected in (int, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return f'expected a number, got {value!r}'
            return self._check_number(value)
        if expected is str:
            if not isinstance(value, str):
                return f'expected a string, got {value!r}'
            if self.choices and value not in self.choices:
                return f'must be one of {", ".join(self.choices)} (got {value!r})'
        return None

    def _check_number(self, value: float) -> Optional[str]:
        if not math.isfinite(value):
            return f'must be finite (got {value})'
        too_low = self.minimum is not None and value < self.minimum
        too_high = self.maximum is not None and value > self.maximum
        if too_low or too_high or (self.positive and value <= 0):
            return f'must be {_range_text(self)} (got {value})'
        return None


def _range_text(spec: ParameterSpec) -> str:
    low = '>' if spec.positive and (spec.minimum is None or spec.minimum <= 0) else '>='
    parts = []
    if spec.minimum is not None or spec.positive:
        parts.append(f'{low} {0 if spec.minimum is None else spec.minimum:g}')
    if spec.maximum is not None:
        parts.append(f'<= {spec.maximum:g}')
    return ' and '.join(parts) if parts else 'any value'


def _plain(value: Any) -> Any:
    """ROS array parameters come back as array.array; nodes want plain lists."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value


CrossCheck = Callable[[Mapping[str, Any]], Optional[str]]
Apply = Callable[[Dict[str, Any]], None]


def declare_validated(node: Node, specs: Iterable[ParameterSpec], *,
                      cross_check: Optional[CrossCheck] = None,
                      apply: Optional[Apply] = None) -> Dict[str, Any]:
    """Declare ``specs`` on ``node``; return the start-up values as a plain dict.

    ``cross_check(values)`` judges combinations (e.g. one timeout below another) and returns a reason
    (naming the parameters) or None. ``apply(changed)`` receives the runtime changes that passed.
    Raises :class:`ParameterError` (one line, naming the parameter) on an invalid start-up value.
    The returned dict stays current: accepted runtime changes are written into it.
    """
    specs = {spec.name: spec for spec in specs}
    values: Dict[str, Any] = {}
    for spec in specs.values():
        try:
            # An empty list does not tell ROS its element type; ours are lists of strings.
            default = (Parameter.Type.STRING_ARRAY if isinstance(spec.default, (list, tuple))
                       and not spec.default else spec.default)
            parameter = node.declare_parameter(spec.name, default, spec.descriptor())
        except Exception as exc:  # rclpy raises several exception types here; all mean "invalid"
            raise ParameterError(f"invalid parameter '{spec.name}': {_one_line(exc)}") from None
        value = _plain(parameter.value)
        if value is None:  # the empty-list default, not overridden
            value = []
        reason = spec.check(value)
        if reason:
            raise ParameterError(f"invalid parameter '{spec.name}': {reason}")
        values[spec.name] = value
    if cross_check is not None:
        reason = cross_check(values)
        if reason:
            raise ParameterError(f'invalid parameters: {reason}')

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

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(after_set)
    return values


def _one_line(exc: BaseException) -> str:
    return ' '.join(str(exc).split()) or type(exc).__name__
