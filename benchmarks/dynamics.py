"""Dynamics: cost of the estimator's process model and of the plant, measured side by side.

- MotorProcessModel (the vectorised fast path) on 1, 11 and 41 columns (41 = sigma points of the
  stacked n = 5, h = 4 window): the 41/1 ratio shows it is vectorised (target < 3);
- the same step on the general FilippovSystem (the N-surface machinery), 41 columns;
- the fast path looped column by column (what vectorisation saves);
- MotorPlant.advance for one 1 ms sample (10 substeps of 1e-4 s).
"""
import timeit

import numpy as np

from rukf_ros.dynamics import MotorPlant, MotorProcessModel


def _columns(m, rng):
    mean = np.array([0.5, 0.0, 0.3, 0.2, 0.02])
    spread = np.array([1e-3, 0.5, 0.05, 0.05, 0.005])
    return mean[:, None] + spread[:, None] * rng.standard_normal((5, m))


def _best_us(fn, number, repeat):
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def run(quick: bool) -> None:
    number, repeat = (300, 3) if quick else (3000, 7)
    rng = np.random.default_rng(0)
    model = MotorProcessModel()
    general = model.filippov_system()
    X = {m: _columns(m, rng) for m in (1, 11, 41)}
    u = 0.35

    fast = {m: _best_us(lambda m=m: model(X[m], u), number, repeat) for m in X}
    general_41 = _best_us(lambda: X[41] + model.dt * general.field(X[41], 0.0, u), max(1, number // 10), repeat)
    looped_41 = _best_us(lambda: [model(X[41][:, j:j + 1], u) for j in range(41)], max(1, number // 10), repeat)
    plant = MotorPlant()
    plant_us = _best_us(lambda: plant.advance(0.3, 1e-3), number, repeat)

    print('| what | us per call | ratio |')
    print('|---|---:|---:|')
    print(f'| process model, 1 column | {fast[1]:.1f} | 1.00 |')
    print(f'| process model, 11 columns (n = 5 sigma points) | {fast[11]:.1f} | {fast[11] / fast[1]:.2f} |')
    print(f'| process model, 41 columns (n = 5, h = 4 window) | {fast[41]:.1f} | {fast[41] / fast[1]:.2f} (target < 3) |')
    print(f'| same step on general FilippovSystem, 41 columns | {general_41:.1f} | {general_41 / fast[41]:.1f}x the fast path |')
    print(f'| fast path looped column by column, 41 columns | {looped_41:.1f} | {looped_41 / fast[41]:.1f}x the vectorised call |')
    print(f'| MotorPlant.advance, one 1 ms sample (10 substeps) | {plant_us:.1f} | |')
