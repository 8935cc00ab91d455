"""The one declaration of a setting, below every other layer (standard library only, no rclpy, no numpy).

* ``schema``  :class:`Setting` (name, default, description, unit, range, choices, length, runtime) and
  :func:`setting`, the dataclass field that carries one; :func:`validate_fields` checks a dataclass
  instance against its fields' declarations; :func:`declarations` lists them (what the nodes' parameter
  tables, docs/ros_interface.md and config/*.yaml are generated from); :func:`from_parameters` /
  :func:`to_parameters` convert to and from written values.

The core's configuration dataclasses (``ControllerGains``, ``WatchdogTimeouts``, ``Plausibility``,
``PaperReference``, ``MotorParameters``, ``FrictionEstimatorConfig``, ``InputRuleSettings``) declare
their fields here, so a range is written once, where the value is used; a constructor argument of a core
class (``MotorPlant``'s substep, ``StampTimeline``'s threshold, ...) is a module-level :class:`Setting` beside
it, which the class validates with and the node lists as its parameter.
"""
from .schema import (
    METADATA_KEY,
    Setting,
    declaration,
    declarations,
    described,
    described_field,
    from_parameters,
    read_none,
    setting,
    settings,
    to_parameters,
    validate_fields,
)

__all__ = [
    'METADATA_KEY', 'Setting', 'declaration', 'declarations', 'described', 'described_field', 'from_parameters',
    'read_none', 'setting', 'settings', 'to_parameters', 'validate_fields',
]
