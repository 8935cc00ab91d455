"""The compiled estimation core against the numpy reference, side by side on the reference bag's inputs.

    python -m benchmarks.run compiled            # full run
    python -m benchmarks.run compiled --quick    # smoke run

Per-step cost of each filter (UKF, paper RUKF h = 4, iterated RUKF h = 4 M = 2) on both backends, at two levels:
``filter.step`` (the filter alone, as a user of rukf_ros.estimation calls it) and ``FrictionEstimator.step_values``
(what the node, replay and the experiment call: input checks, the step, the published row). The two backends run
interleaved, best of several rounds, CPU time of this thread, so that load from other processes hits them alike.
Targets: iterated <= 15 us, UKF <= 3 us, paper RUKF <= 8 us per step, each >= 25x faster than the reference.

Then the compile costs, each in a fresh process: cold (an empty numba cache: every kernel compiled) and warm
(the cache from the cold run: loaded), as :func:`rukf_ros.motor_estimator.compiled.warm_up` reports them, and
the time from process start to the first estimate of a FrictionEstimator with the cache present.
"""
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rukf_ros.bag.reader import BagReader
from rukf_ros.estimation.blas_threads import limit_blas_threads
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig

REFERENCE_BAG = Path(__file__).resolve().parents[1] / 'bags' / 'reference_run'
FILTERS = (('ukf', {}), ('rukf', {'horizon': 4}), ('irukf', {'horizon': 4, 'iterations': 2}))
TARGET_US = {'ukf': 3.0, 'rukf': 8.0, 'irukf': 15.0}


def bag_inputs(count):
    series = BagReader(REFERENCE_BAG).joint_states(['/motor/encoder'])['/motor/encoder']
    return (series.stamp[:count].tolist(), series.column('position', 'motor_joint')[:count].tolist(),
            series.column('effort', 'motor_joint')[:count].tolist())


def _filter_cost(estimator, settings, backend, inputs):
    stamps, angles, torques = inputs
    flt = FrictionEstimator(FrictionEstimatorConfig(estimator=estimator, backend=backend, **settings)).filter
    ys = [np.array([a]) for a in angles]
    us = [(t, 1e-3) for t in torques]
    start = time.thread_time()
    for y, u in zip(ys, us):
        flt.step(y, u)
    return (time.thread_time() - start) / len(ys)


def _estimator_cost(estimator, settings, backend, inputs):
    est = FrictionEstimator(FrictionEstimatorConfig(estimator=estimator, backend=backend, **settings))
    step = est.step_values
    start = time.thread_time()
    for sample in zip(*inputs):
        step(*sample)
    return (time.thread_time() - start) / len(inputs[0])


def step_costs(quick):
    rounds = 2 if quick else 5
    inputs = bag_inputs(1000 if quick else 5000)
    short = tuple(v[:300] for v in inputs)
    for estimator, settings in FILTERS:          # compile (or load) before timing
        _filter_cost(estimator, settings, 'compiled', short)
    print('| filter | level | reference (us) | compiled (us) | speed-up | target |')
    print('|---|---|---:|---:|---:|---|')
    for estimator, settings in FILTERS:
        for level, cost in (('filter.step', _filter_cost), ('FrictionEstimator.step_values', _estimator_cost)):
            best = {'reference': np.inf, 'compiled': np.inf}
            for _ in range(rounds):
                for backend in best:
                    data = short if backend == 'reference' and quick else inputs
                    best[backend] = min(best[backend], cost(estimator, settings, backend, data))
            ref, com = best['reference'] * 1e6, best['compiled'] * 1e6
            target = f'<= {TARGET_US[estimator]:g} us, >= 25x' if level == 'filter.step' else ''
            print(f'| {estimator} | {level} | {ref:.1f} | {com:.2f} | {ref / com:.1f}x | {target} |')


_PROBE = '''
import time
start = time.perf_counter()
from rukf_ros.motor_estimator import compiled
if {warm_up}:
    seconds = compiled.warm_up()
    print('warm_up', seconds)
else:
    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator
    FrictionEstimator().step(0.0, 0.0, 0.1)
    print('first_estimate', time.perf_counter() - start)
'''


def _probe(cache_dir, warm_up):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    start = time.perf_counter()
    done = subprocess.run([sys.executable, '-c', _PROBE.format(warm_up=warm_up)], env=env, capture_output=True,
                          text=True, check=True)
    wall = time.perf_counter() - start
    key, value = done.stdout.split()[-2:]
    return float(value), wall


def compile_costs():
    with tempfile.TemporaryDirectory(prefix='rukf-numba-cache-') as cache:
        cold, cold_wall = _probe(cache, True)
        warm, warm_wall = _probe(cache, True)
        first, first_wall = _probe(cache, False)
    print()
    print('| what (fresh process) | inside (s) | process wall (s) |')
    print('|---|---:|---:|')
    print(f'| warm_up, empty cache (cold compile of every kernel) | {cold:.1f} | {cold_wall:.1f} |')
    print(f'| warm_up, cache present | {warm:.2f} | {warm_wall:.2f} |')
    print(f'| start to first estimate (default irukf, cache present) | {first:.2f} | {first_wall:.2f} |')


def run(quick: bool) -> None:
    limit_blas_threads(1)
    step_costs(quick)
    compile_costs()
