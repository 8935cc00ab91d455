"""Dynamics: cost of the estimator's process model and of the plant, measured side by side.

- MotorProcessModel (the vectorised fast path) on 1, 11 and 44 columns (11 = one n = 5 sigma set, what
  the UKF propagates; 44 = the four open chains the RUKF h = 4 propagates in its one fx call per step),
  once with every column slipping and once with columns on the stick band: the 44/1 ratio shows it is
  vectorised (target < 3);
- the same step on the general FilippovSystem (the N-surface machinery), 41 columns;
- the fast path looped column by column (what vectorisation saves);
- MotorPlant.advance for one 1 ms sample (10 substeps of 1e-4 s), Encoder.measure of one angle.
"""
import timeit

import numpy as np

from rukf_ros.dynamics import Encoder, MotorPlant, MotorProcessModel


def _columns(m, rng, omega_spread=0.5):
    mean = np.array([0.5, 0.0, 0.3, 0.2, 0.02])
    spread = np.array([1e-3, omega_spread, 0.05, 0.05, 0.005])
    X = mean[:, None] + spread[:, None] * rng.standard_normal((5, m))
    return X


def _best_us(fn, number, repeat):
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def run(quick: bool) -> None:
    number, repeat = (300, 3) if quick else (3000, 7)
    rng = np.random.default_rng(0)
    model = MotorProcessModel()
    general = model.filippov_system()
    u = 0.35
    eps = model.dt * (u + 0.5) / model.J                         # the stick band |omega| < eps
    X = {m: _columns(m, rng) for m in (1, 11, 44)}               # some columns on the band
    slipping = {m: x.copy() for m, x in X.items()}
    for x in slipping.values():                                  # every column off the band
        x[1] = np.where(x[1] >= 0.0, 1.0 + np.abs(x[1]), -1.0 - np.abs(x[1]))
    assert all((np.abs(x[1]) < eps).any() for m, x in X.items() if m > 1)

    fast = {m: _best_us(lambda m=m: model(X[m], u), number, repeat) for m in X}
    slip = {m: _best_us(lambda m=m: model(slipping[m], u), number, repeat) for m in X}
    general_44 = _best_us(lambda: X[44] + model.dt * general.field(X[44], 0.0, u), max(1, number // 10), repeat)
    looped_44 = _best_us(lambda: [model(X[44][:, j:j + 1], u) for j in range(44)], max(1, number // 10), repeat)
    plant = MotorPlant()
    plant_us = _best_us(lambda: plant.advance(0.3, 1e-3), number, repeat)
    encoder = Encoder()
    encoder_us = _best_us(lambda: encoder.measure(1.2345), number, repeat)

    print('| what | us per call | ratio |')
    print('|---|---:|---:|')
    print(f'| process model, 1 column | {fast[1]:.1f} | 1.00 |')
    print(f'| process model, 11 columns, some on the stick band (UKF sigma set) | {fast[11]:.1f} '
          f'| {fast[11] / fast[1]:.2f} |')
    print(f'| process model, 11 columns, all slipping | {slip[11]:.1f} | {slip[11] / fast[1]:.2f} |')
    print(f'| process model, 44 columns, some on the band (RUKF h = 4: 4 chains, one call) | {fast[44]:.1f} '
          f'| {fast[44] / fast[1]:.2f} (target < 3) |')
    print(f'| process model, 44 columns, all slipping | {slip[44]:.1f} | {slip[44] / fast[1]:.2f} |')
    print(f'| same step on general FilippovSystem, 44 columns | {general_44:.1f} '
          f'| {general_44 / fast[44]:.1f}x the fast path |')
    print(f'| fast path looped column by column, 44 columns | {looped_44:.1f} '
          f'| {looped_44 / fast[44]:.1f}x the vectorised call |')
    print(f'| MotorPlant.advance, one 1 ms sample (10 substeps) | {plant_us:.1f} | |')
    print(f'| Encoder.measure, one angle | {encoder_us:.2f} | |')
