"""Speed of the offline closed loop (paper Section 4) and where each 1 ms sample's time goes.

    python -m benchmarks.run closed_loop          # 20 s simulated per configuration
    python -m benchmarks.run closed_loop --quick  # 3 s

Part 1 runs the whole loop (plant, encoder, estimator, controller) for UKF, the paper's RUKF h = 1, 2, 4
and the iterated RUKF h = 4 (M = 2, the report's choice) and prints the real-time factor; the target is
RUKF h = 4 and IRUKF h = 4 at >= 5x real time (<= 200 us per sample), which is what a 400 s run in under
80 s needs. Part 2 replays the RUKF h = 4 run's own inputs through each
component alone, so the shares add up to the loop and show whose code the time is spent in.
"""
import time

import numpy as np

from rukf_ros.control.law import FrictionCompensatingPD
from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.estimation.blas_threads import limit_blas_threads
from rukf_ros.experiment.cli import make_config
from rukf_ros.experiment.closed_loop import run_closed_loop
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator

TARGET_FACTOR = 5.0
IRUKF_ITERATIONS = 2


def _per_sample_us(seconds, steps):
    return 1e6 * seconds / steps


def _time(fn, steps, repeats=1):
    """Best of ``repeats`` runs of ``fn`` (a loop over ``steps`` samples), in us per sample."""
    best = float('inf')
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return _per_sample_us(best, steps)


def run(quick: bool) -> None:
    limit_blas_threads(1)
    duration = 3.0 if quick else 20.0
    repeats = 1 if quick else 3
    print(f'closed loop, {duration:g} s simulated at 1 kHz per configuration (unbiased basis), '
          f'best of {repeats} (the machine is shared: the best run is the least disturbed one)')
    print(f'{"configuration":<16}{"wall (s)":>10}{"x real time":>13}{"us/sample":>11}{"target":>9}'
          f'{"worst x rt":>12}')
    traces = {}
    for estimator, horizon in (('ukf', 1), ('rukf', 1), ('rukf', 2), ('rukf', 4), ('irukf', 4)):
        config = make_config(estimator, horizon, 2.4, duration, seed=0, iterations=IRUKF_ITERATIONS)
        runs = [run_closed_loop(config) for _ in range(repeats)]
        walls = [r.meta['wall_time'] for r in runs]
        trace = runs[int(np.argmin(walls))]
        wall = min(walls)
        traces[(estimator, horizon)] = (config, trace)
        label = {'ukf': 'UKF', 'rukf': f'RUKF h={horizon}'}.get(estimator, f'IRUKF h={horizon} M={IRUKF_ITERATIONS}')
        verdict = ''
        if horizon == 4:
            verdict = 'met' if duration / wall >= TARGET_FACTOR else 'MISSED'
        print(f'{label:<16}{wall:>10.2f}{duration / wall:>13.2f}{_per_sample_us(wall, config.steps):>11.0f}'
              f'{verdict:>9}{duration / max(walls):>12.2f}')

    config, trace = traces[('rukf', 4)]
    steps = config.steps
    torques = trace['torque']
    thetas = trace['theta']
    print(f'\nwhere the time goes (RUKF h=4, its own inputs replayed through each part, best of {repeats}; '
          f'us per sample)')

    def plant_loop():
        plant = MotorPlant(MotorParameters(J=config.J, alpha=config.true_alpha, omega_s=config.true_omega_s),
                           substep=config.plant_substep)
        for u in torques.tolist():
            plant.advance(u, config.dt)

    encoder = Encoder(config.counts_per_rev)

    def encoder_loop():
        for th in thetas.tolist():
            encoder.measure(th)

    torque_prev = np.concatenate([[0.0], torques[:-1]]).tolist()
    stamps, angles = trace['t'].tolist(), trace['angle_measured'].tolist()
    def estimator_loop():
        estimator = FrictionEstimator(config.estimator)
        for k in range(steps):
            estimator.step(stamps[k], angles[k], torque_prev[k])

    bare = FrictionEstimator(config.estimator)

    def filter_loop():
        f = FrictionEstimator(config.estimator).filter      # as the assembly calls it: nominal Q
        for k in range(steps):
            f.step(np.array([angles[k]]), u=(torque_prev[k], config.dt))

    model = bare.process_model
    # The RUKF propagates all its open window chains in one call: h (2n + 1) columns.
    chain_columns = config.estimator.horizon * (2 * model.n + 1) if config.estimator.estimator == 'rukf' \
        else 2 * model.n + 1
    X = np.tile(np.array([0.0, 1.0, 0.3, 0.2, 0.02])[:, None], (1, chain_columns)) + 1e-3

    def model_loop():
        for k in range(steps):
            model(X, (torque_prev[k], config.dt))

    packed = FrictionEstimator(config.estimator)
    mean, cov = packed.filter.mean, packed.filter.cov

    def package_loop():
        for k in range(steps):
            packed._package(stamps[k], mean, cov)

    law = FrictionCompensatingPD(config.gains, J=config.estimator.J, omega_s=config.estimator.omega_s)
    ref = config.reference.evaluate(trace['t'])
    rows = list(zip(ref.theta.tolist(), ref.omega.tolist(), ref.alpha.tolist(), trace['theta_hat'].tolist(),
                    trace['omega_hat'].tolist(), trace.alpha_hat))

    def law_loop():
        for row in rows:
            law.torque(*row)

    loop_us = _per_sample_us(trace.meta['wall_time'], steps)
    parts = [('plant.advance (10 substeps)', _time(plant_loop, steps, repeats)),
             ('encoder.measure', _time(encoder_loop, steps, repeats)),
             ('FrictionEstimator.step', _time(estimator_loop, steps, repeats)),
             ('  of which RUKF step (filter alone)', _time(filter_loop, steps, repeats)),
             (f'  of which the process-model call ({chain_columns} cols)', _time(model_loop, steps, repeats)),
             ('  of which packaging the estimate', _time(package_loop, steps, repeats)),
             ('controller law', _time(law_loop, steps, repeats))]
    for name, us in parts:
        print(f'  {name:<44}{us:>8.1f}{100 * us / loop_us:>7.0f} %')
    print(f'  {"whole loop":<44}{loop_us:>8.1f}    100 %   (budget for {TARGET_FACTOR:g}x: {1000 / TARGET_FACTOR:.0f})')
