"""The one declaration of a setting (a configuration field, a node parameter): name, default, unit,
description, allowed range, whether it may change while running, and how it is written where ``None``
cannot be (a ROS parameter). No ROS here: the nodes turn a :class:`Setting` into a ROS descriptor
(rukf_ros.nodes.parameters), docs/ros_interface.md and config/*.yaml are generated from the same objects
(``python -m rukf_ros.nodes.interface --write``), and a configuration dataclass validates its fields with
them (:func:`validate_fields`). Standard library only, so every layer can declare its settings here.

A configuration dataclass declares each field once, with its default and this description::

    J: float = setting(0.01, 'model moment of inertia', unit='kg m^2', positive=True, maximum=1e3)

and everything that exposes the configuration (the estimator node's ROS parameters, its documentation,
its validation) is generated from the fields, so a new field shows up everywhere by itself. A node's own
parameters are :class:`Setting` rows too (``Setting('joint_name', 'motor_joint', 'joint name ...')``).

Conventions: ranges are inclusive (as ROS's ``FloatingPointRange``); ``positive`` additionally excludes
zero; ``choices`` restricts a string; ``length`` fixes the size of a list. ``none_as``: a field whose
default is ``None`` ("derive it") is written as this value instead (e.g. ``measurement_variance`` 0 =
the encoder quantisation variance); :func:`from_parameters` turns it back into ``None``.
"""
import dataclasses
import functools
import math
import numbers
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

#: Key of a :class:`Setting` in a dataclass field's ``metadata``.
METADATA_KEY = 'setting'


@dataclass(frozen=True)
class Setting:
    """One setting: ``name``, ``default`` (which fixes the type), ``description`` and ``unit`` (for
    people), the allowed values (``minimum``/``maximum`` inclusive, ``positive`` excludes 0, ``choices``,
    ``length``), ``runtime`` (safe to change while running: gains, noise levels; everything else is fixed
    at start-up) and ``none_as`` (how a ``None`` default is written)."""

    name: str
    default: Any
    description: str
    unit: str = ''
    minimum: float | None = None
    maximum: float | None = None
    positive: bool = False
    choices: Sequence[str] = ()
    length: int | None = None
    runtime: bool = False
    none_as: Any = None

    @property
    def text(self) -> str:
        """The description with the unit, as users read it (``(s)`` appended when a unit is given)."""
        return f'{self.description} ({self.unit})' if self.unit else self.description

    @property
    def is_float(self) -> bool:
        """A float or a list of floats: an integer given for it is converted."""
        if isinstance(self.default, (list, tuple)):
            return bool(self.default) and all(isinstance(v, float) for v in self.default)
        return isinstance(self.default, float)

    @property
    def is_empty_list(self) -> bool:
        """Whether the default is an empty list (its element type then comes from the declaration)."""
        return isinstance(self.default, (list, tuple)) and not self.default

    def range_text(self) -> str:
        """The allowed numbers in words: ``> 0 and <= 1000``, ``>= 1``, ``any value``."""
        low = '>' if self.positive and (self.minimum is None or self.minimum <= 0) else '>='
        parts = []
        if self.minimum is not None or self.positive:
            parts.append(f'{low} {_number(0 if self.minimum is None or low == ">" else self.minimum)}')
        if self.maximum is not None:
            parts.append(f'<= {_number(self.maximum)}')
        return ' and '.join(parts) if parts else 'any value'

    def check(self, value: Any) -> str | None:
        """Why ``value`` is not allowed, or None if it is (the default's type, range, choices, length;
        numpy numbers count as numbers)."""
        default = self.default
        if isinstance(default, (list, tuple)):
            if isinstance(value, (str, bytes)) or not (isinstance(value, (list, tuple)) or hasattr(value, 'tolist')):
                return f'expected a list, got {value!r}'
            items = list(value)
            if self.length is not None and len(items) != self.length:
                return f'expected {self.length} values, got {len(items)}'
            if default and not isinstance(default[0], str):
                for v in items:
                    reason = self._check_number(v, float)
                    if reason:
                        return reason
            return None
        if isinstance(default, bool):
            return None if _is_bool(value) else f'expected a bool, got {value!r}'
        if isinstance(default, (int, float)):
            return self._check_number(value, type(default))
        if isinstance(default, str):
            if not isinstance(value, str):
                return f'expected a string, got {value!r}'
            if self.choices and value not in self.choices:
                return f'must be one of {", ".join(self.choices)} (got {value!r})'
        return None

    def validate(self, value: Any) -> None:
        """Raise ``ValueError`` ``'<name>: <why>'`` unless ``value`` is allowed (:meth:`check`): for a value
        given outside a dataclass (a constructor argument declared as a module-level Setting)."""
        reason = self.check(value)
        if reason:
            raise ValueError(f'{self.name}: {reason}')

    def _check_number(self, value: Any, kind: type) -> str | None:
        if _is_bool(value) or not isinstance(value, numbers.Real):
            return f'expected a number, got {value!r}'
        if kind is int and not isinstance(value, numbers.Integral):
            return f'expected an integer, got {value!r}'
        if not math.isfinite(value):
            return f'must be finite (got {value})'
        number = float(value)           # a finite Real: int, float or numpy scalar
        too_low = self.minimum is not None and number < self.minimum
        too_high = self.maximum is not None and number > self.maximum
        if too_low or too_high or (self.positive and number <= 0):
            return f'must be {self.range_text()} (got {value})'
        return None


def _is_bool(value) -> bool:
    kind = type(value)     # numpy's bool too, without importing numpy here
    return isinstance(value, bool) or (kind.__module__ == 'numpy' and kind.__name__ in ('bool', 'bool_'))


def _number(value) -> str:
    return str(value) if isinstance(value, int) else f'{value:g}'


def setting(default, description: str, **options) -> Any:
    """A dataclass field with ``default`` and its :class:`Setting` (``options`` are the Setting's
    fields; the name is the field's, filled in by :func:`declarations`)."""
    return dataclasses.field(default=default, metadata={METADATA_KEY: Setting('', default, description, **options)})


def described(field: dataclasses.Field) -> bool:
    """Whether ``field`` carries a :class:`Setting` (every field should)."""
    return isinstance(field.metadata.get(METADATA_KEY), Setting)


def described_field(cls, name: str) -> bool:
    """Whether the field ``name`` of the dataclass ``cls`` is declared with :func:`setting`."""
    return any(f.name == name and described(f) for f in dataclasses.fields(cls))


@functools.cache
def declarations(cls) -> tuple[Setting, ...]:
    """One :class:`Setting` per field of the dataclass ``cls``, in order, named after the field, with the
    default as written (a ``None`` default as ``none_as``, tuples as lists whose length is fixed).

    A field without a :class:`Setting` still appears, described by its name only; a ``None`` default
    without ``none_as`` cannot be written and raises ``TypeError`` naming the field."""
    return tuple(_declaration(cls, field) for field in dataclasses.fields(cls))


def declaration(cls, name: str) -> Setting:
    """The :class:`Setting` of the field ``name`` of the dataclass ``cls`` (see :func:`declarations`)."""
    return _declaration(cls, next(f for f in dataclasses.fields(cls) if f.name == name))


def _declaration(cls, field: dataclasses.Field) -> Setting:
    info = field.metadata.get(METADATA_KEY)
    if not isinstance(info, Setting):
        info = Setting(field.name, field.default, f'{field.name} ({cls.__name__}; no description yet)')
    default = field.default
    if default is dataclasses.MISSING:
        raise TypeError(f'{cls.__name__}.{field.name}: a setting needs a default')
    if default is None:
        if info.none_as is None:
            raise TypeError(f'{cls.__name__}.{field.name}: a None default needs none_as')
        default = info.none_as
    length = info.length
    if isinstance(default, (tuple, list)):
        default, length = list(default), len(default)
    return dataclasses.replace(info, name=field.name, default=default, length=length)


def settings(cls) -> Iterator[tuple[str, Any, Setting]]:
    """``(name, default as written, Setting)`` for every field of ``cls`` (:func:`declarations`)."""
    for spec in declarations(cls):
        yield spec.name, spec.default, spec


def validate_fields(config) -> None:
    """Check every field of the dataclass instance ``config`` against its :class:`Setting` (type, range,
    choices, length); raise ``ValueError`` naming the first field that fails. ``None`` is accepted where
    the default is ``None`` (the field's own ``__post_init__`` judges what else it needs)."""
    # (mypy takes a class's unbound __hash__ for the Hashable protocol's; classes are hashable.)
    specs = declarations(type(config))  # type: ignore[arg-type]
    for field, spec in zip(dataclasses.fields(config), specs):   # declared once per class
        if not described(field):
            continue
        value = getattr(config, field.name)
        if value is None and field.default is None:
            continue
        spec.validate(value)                # (named after the field)


def read_none(cls, values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` (a mapping of written settings) with each field's ``none_as`` value as ``None``;
    other keys and values unchanged."""
    out = dict(values)
    for field in dataclasses.fields(cls):
        info = field.metadata.get(METADATA_KEY)
        if (field.name in out and isinstance(info, Setting) and info.none_as is not None
                and out[field.name] == info.none_as):
            out[field.name] = None
    return out


def from_parameters(cls, values: Mapping[str, Any]):
    """The dataclass ``cls`` from written values (every field by name; extra keys ignored): the
    ``none_as`` value of a field becomes ``None`` (:func:`read_none`), lists become tuples.
    Validation (``ValueError`` naming the field) is the dataclass's."""
    values = read_none(cls, values)
    fields: dict[str, Any] = {}
    for field in dataclasses.fields(cls):
        value = values[field.name]
        fields[field.name] = tuple(value) if isinstance(value, list) else value
    return cls(**fields)


def to_parameters(config) -> dict[str, Any]:
    """Inverse of :func:`from_parameters`: every field as written (``None`` as ``none_as``)."""
    values: dict[str, Any] = {}
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        info = field.metadata.get(METADATA_KEY)
        if value is None and isinstance(info, Setting):
            value = info.none_as
        values[field.name] = list(value) if isinstance(value, tuple) else value
    return values
