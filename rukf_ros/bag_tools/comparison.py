"""Comparing replayed (or live) estimates with the ones recorded in a bag, matched by stamp."""
import math
from dataclasses import dataclass

import numpy as np

from rukf_ros.bag.reader import JointStateSeries

#: Compared quantities: theta, omega, friction torque (the state estimate topic), alpha0..2 (the friction
#: parameters topic).
QUANTITIES = ('theta', 'omega', 'friction_torque', 'alpha0', 'alpha1', 'alpha2')


@dataclass
class Difference:
    quantity: str
    matched: int
    rms: float
    max_abs: float
    recorded_rms: float     # scale of the recorded values, to read the difference against


def difference_table(differences: list[Difference], indent: str = '    ') -> list[str]:
    lines = [f'{indent}{"quantity":<16} {"matched":>8} {"RMS diff":>11} {"max |diff|":>11} {"RMS value":>11}']
    for d in differences:
        lines.append(f'{indent}{d.quantity:<16} {d.matched:>8} {d.rms:>11.3e} {d.max_abs:>11.3e} '
                     f'{d.recorded_rms:>11.3e}')
    return lines


def recorded_quantities(estimate: JointStateSeries | None, parameters: JointStateSeries | None,
                        joint: str) -> dict[str, tuple]:
    """``{quantity: (stamp_ns, values)}`` of the estimates recorded in a bag (those present)."""
    out = {}
    if estimate is not None and len(estimate) and joint in estimate.name:
        column = estimate.name.index(joint)
        for quantity, field_name in (('theta', 'position'), ('omega', 'velocity'), ('friction_torque', 'effort')):
            values = getattr(estimate, field_name)
            if values.shape[1] > column:
                out[quantity] = (estimate.stamp_ns, values[:, column])
    if parameters is not None and len(parameters):
        for k in range(3):
            name = f'alpha{k}'
            if name in parameters.name and parameters.position.shape[1] > parameters.name.index(name):
                out[name] = (parameters.stamp_ns, parameters.position[:, parameters.name.index(name)])
    return out


def compare(new: dict[str, tuple], recorded: dict[str, tuple]) -> list[Difference]:
    """Per quantity both sides have (``{quantity: (stamp_ns, values)}``): RMS and max |new - recorded|
    over the stamps both have."""
    differences = []
    for quantity in QUANTITIES:
        if quantity not in recorded or quantity not in new:
            continue
        stamps, values = recorded[quantity]
        new_stamps, new_values = new[quantity]
        _, i_new, i_rec = np.intersect1d(new_stamps, stamps, assume_unique=False, return_indices=True)
        if len(i_new) == 0:
            differences.append(Difference(quantity, 0, math.nan, math.nan, math.nan))
            continue
        delta = new_values[i_new] - values[i_rec]
        differences.append(Difference(quantity, len(i_new), float(np.sqrt(np.mean(delta ** 2))),
                                      float(np.max(np.abs(delta))),
                                      float(np.sqrt(np.mean(values[i_rec] ** 2)))))
    return differences
