"""What a configuration field means to its users: description, allowed range, whether it may change
while running, and how it is written where ``None`` cannot be (a ROS parameter).

A configuration dataclass declares each field once, with its default and this description::

    J: float = setting(0.01, 'model moment of inertia (kg m^2)', positive=True, maximum=1e3)

and everything that exposes the configuration (the estimator node's ROS parameters, its
documentation) is generated from the fields, so a new field shows up everywhere by itself. The
range here is the one offered to users (a node refuses values outside it); the dataclass's own
validation stays the last word and must accept every value in the range.

``none_as``: a field whose default is ``None`` ("derive it") is written as this value instead
(e.g. ``measurement_variance`` 0 = the encoder quantisation variance); :func:`from_parameters`
turns it back into ``None``.
"""
import dataclasses
from dataclasses import dataclass
from typing import Any, Dict, Iterator, Mapping, Optional, Sequence, Tuple

#: Key of a :class:`Setting` in a dataclass field's ``metadata``.
METADATA_KEY = 'setting'


@dataclass(frozen=True)
class Setting:
    """Description, range (inclusive; ``positive`` excludes 0), choices and mutability of a field."""

    description: str
    minimum: Optional[float] = None
    maximum: Optional[float] = None
    positive: bool = False
    choices: Sequence[str] = ()
    runtime: bool = False          # safe to change while running (noise levels)
    none_as: Any = None            # how ``None`` is written where it cannot be


def setting(default, description: str, **options) -> Any:
    """A dataclass field with ``default`` and a :class:`Setting` (``options`` are its fields)."""
    return dataclasses.field(default=default, metadata={METADATA_KEY: Setting(description, **options)})


def described(field: dataclasses.Field) -> bool:
    """Whether ``field`` carries a :class:`Setting` (every field should)."""
    return isinstance(field.metadata.get(METADATA_KEY), Setting)


def settings(cls) -> Iterator[Tuple[str, Any, Setting]]:
    """``(name, default as written, Setting)`` for every field of the dataclass ``cls``, in order.

    A field without a :class:`Setting` still appears, described by its name only; a ``None``
    default without ``none_as`` cannot be written and raises ``TypeError`` naming the field.
    Tuples are written as lists.
    """
    for field in dataclasses.fields(cls):
        info = field.metadata.get(METADATA_KEY)
        if not isinstance(info, Setting):
            info = Setting(f'{field.name} ({cls.__name__}; no description yet)')
        default = field.default
        if default is dataclasses.MISSING:
            raise TypeError(f'{cls.__name__}.{field.name}: a setting needs a default')
        if default is None:
            if info.none_as is None:
                raise TypeError(f'{cls.__name__}.{field.name}: a None default needs none_as')
            default = info.none_as
        if isinstance(default, tuple):
            default = list(default)
        yield field.name, default, info


def read_none(cls, values: Mapping[str, Any]) -> Dict[str, Any]:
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
    fields: Dict[str, Any] = {}
    for field in dataclasses.fields(cls):
        value = values[field.name]
        fields[field.name] = tuple(value) if isinstance(value, list) else value
    return cls(**fields)


def to_parameters(config) -> Dict[str, Any]:
    """Inverse of :func:`from_parameters`: every field as written (``None`` as ``none_as``)."""
    values: Dict[str, Any] = {}
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        info = field.metadata.get(METADATA_KEY)
        if value is None and isinstance(info, Setting):
            value = info.none_as
        values[field.name] = list(value) if isinstance(value, tuple) else value
    return values
