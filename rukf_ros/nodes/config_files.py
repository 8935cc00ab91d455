"""config/<node>.yaml, generated from the node's parameter declarations.

Each file holds every parameter of its node with its declared default. What people wrote stays: the
header comment, the order of the parameters, each parameter's trailing comment (and the comment lines under
it), and the spelling of a value that already equals the default (``1.0e-8``). A parameter declared anew
gets a line of its own after the one declared before it (its unit as the comment), a parameter no longer
declared is dropped, and a value that differs from the default is rewritten. rclpy's own parameters
(``use_sim_time``) are kept where given. Files of other settings than the defaults
(``rukf_estimator_robot.yaml``) are not generated; :func:`problems` checks that every value in them is a
declared parameter's and valid.

    python -m rukf_ros.nodes.interface --write    # rewrites docs/ros_interface.md and these files
"""
import math
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import yaml

from rukf_ros.settings import Setting

#: Parameters rclpy declares itself: allowed in a file, never generated.
ROS_OWN = ('use_sim_time',)

_INDENT = '    '
_KEY = re.compile(r'^    (?P<name>[A-Za-z_][A-Za-z0-9_.]*):(?P<value>[^#]*?)(?P<pad>\s*)(?P<comment>#.*)?$')


def yaml_value(value: Any) -> str:
    """``value`` as YAML that loads back to the same value and type (a float always with a dot or exponent
    PyYAML reads as a float: ``1.0e-08``, not ``1e-08``, which YAML 1.1 reads as a string)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        if not math.isfinite(value):
            return '.nan' if math.isnan(value) else ('.inf' if value > 0 else '-.inf')
        text = repr(value)
        mantissa, _, exponent = text.partition('e')
        if exponent and '.' not in mantissa:
            text = f'{mantissa}.0e{exponent}'
        return text
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        plain = value and yaml.safe_load(value) == value and value.strip() == value
        return value if plain else "'" + value.replace("'", "''") + "'"
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(yaml_value(v) for v in value) + ']'
    raise TypeError(f'no YAML form for {value!r}')


def _same(text: str, value: Any) -> bool:
    """Whether the YAML ``text`` is ``value`` (of the same type: 1 is not 1.0)."""
    try:
        loaded = yaml.safe_load(text)
    except yaml.YAMLError:
        return False
    if isinstance(value, (list, tuple)):
        return (isinstance(loaded, list) and len(loaded) == len(value)
                and all(type(a) is type(b) and a == b for a, b in zip(loaded, value)))
    return type(loaded) is type(value) and loaded == value


def _blocks(text: str, node_name: str) -> tuple[list[str], dict]:
    """The header lines (up to ``ros__parameters:``) and, per parameter, its line and the comment lines under it."""
    lines = text.splitlines()
    start = lines.index('  ros__parameters:') + 1 if '  ros__parameters:' in lines else len(lines)
    header = lines[:start] if start < len(lines) or lines else [f'{node_name}:', '  ros__parameters:']
    blocks, current = {}, None
    for line in lines[start:]:
        match = _KEY.match(line)
        if match:
            current = match.group('name')
            blocks[current] = [line]
        elif current is not None and line.strip().startswith('#'):
            blocks[current].append(line)
    return header, blocks


def _line(spec: Setting, old: list[str] | None) -> list[str]:
    value = yaml_value(spec.default)
    if old is None:
        return [f'{_INDENT}{spec.name}: {value}' + (f'  # {spec.unit}' if spec.unit else '')]
    match = _KEY.match(old[0])
    if _same(match.group('value').strip(), spec.default):
        return old
    comment = match.group('comment')
    if not comment:
        return [f'{_INDENT}{spec.name}: {value}'] + old[1:]
    column = len(old[0]) - len(comment)                 # keep the comment where it was, if the value fits
    start = f'{_INDENT}{spec.name}: {value}'
    return [start + ' ' * max(2, column - len(start)) + comment] + old[1:]


def render(node_name: str, specs: Iterable[Setting], existing: str = '') -> str:
    """The defaults file of ``node_name`` for ``specs``, keeping what ``existing`` (the file as it is) says
    in words (module docstring)."""
    header, blocks = _blocks(existing, node_name)
    specs = list(specs)
    order = [name for name in blocks if any(spec.name == name for spec in specs)]
    for index, spec in enumerate(specs):                 # a new one after the one declared before it
        if spec.name not in order:
            before = [s.name for s in specs[:index] if s.name in order]
            order.insert(order.index(before[-1]) + 1 if before else 0, spec.name)
    by_name = {spec.name: spec for spec in specs}
    lines = list(header)
    for name in order:
        lines += _line(by_name[name], blocks.get(name))
    for name in ROS_OWN:
        lines += blocks.get(name, [])
    return '\n'.join(lines) + '\n'


def problems(path: Path, node_name: str, specs: Sequence[Setting]) -> list[str]:
    """What is wrong with a parameter file of ``node_name``: a parameter it does not declare, or an invalid value
    (one line each, naming the file and the parameter)."""
    declared = {spec.name: spec for spec in specs}
    try:
        values = yaml.safe_load(path.read_text(encoding='utf-8'))[node_name]['ros__parameters']
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        return [f'{path}: not a parameter file of {node_name} ({exc})']
    found = []
    for name, value in values.items():
        spec = declared.get(name)
        if spec is None:
            if name not in ROS_OWN:
                found.append(f"{path}: '{name}' is not a parameter of {node_name}")
            continue
        reason = spec.check(value)
        if reason:
            found.append(f"{path}: '{name}': {reason}")
    return found
