"""The omega_s bound trap (issue 23 item 6, issue 24 item 4): omega_s_hat of 40 s closed loops with omega_s
estimated, with and without log_omega_s_memory.

    python -m benchmarks.omega_s_trap glitch --estimators ukf,irukf --memory 0 10
    python -m benchmarks.omega_s_trap biased --estimators ukf,rukf --seeds 0,1,2,3,4,5 --memory 0 10

``glitch``: the effort the estimator is fed is scaled (x-1, x3) for 2 s from t = 10 s, true omega_s 2.4, started at
2.4; ``biased``: started at 0.01, no glitch. Prints omega_s_hat at a few times.
"""
import argparse

import numpy as np

import rukf_ros.experiment.closed_loop as closed_loop
from rukf_ros.experiment.cli import make_config
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator


def _glitched(scale, start=10.0, length=2.0):
    class Glitched(FrictionEstimator):
        def step(self, stamp, angle, torque):
            return super().step(stamp, angle, scale * torque if start <= stamp < start + length else torque)
    return Glitched


def run(estimator, omega_s, duration, seed, memory, scale=1.0):
    config = make_config(estimator, omega_s=omega_s, duration=duration, seed=seed, estimate_omega_s=True)
    config = config.replace(estimator=config.estimator.replace(log_omega_s_memory=memory))
    original = closed_loop.FrictionEstimator
    closed_loop.FrictionEstimator = _glitched(scale)
    try:
        return closed_loop.run_closed_loop(config)
    finally:
        closed_loop.FrictionEstimator = original


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('mode', choices=('glitch', 'biased'))
    parser.add_argument('--estimators', default='ukf,irukf')
    parser.add_argument('--seeds', default='0')
    parser.add_argument('--duration', type=float, default=40.0)
    parser.add_argument('--memory', type=float, nargs='+', default=[0.0, 10.0])
    args = parser.parse_args(argv)
    times = np.array([10, 12, 14, 17, 22, 30, 40]) if args.mode == 'glitch' else np.linspace(5, 40, 8)
    times = times[times <= args.duration]
    for memory in args.memory:
        for name in args.estimators.split(','):
            for seed in (int(s) for s in args.seeds.split(',')):
                for scale in ((-1.0, 3.0) if args.mode == 'glitch' else (1.0,)):
                    trace = run(name, 2.4 if args.mode == 'glitch' else 0.01, args.duration, seed, memory, scale)
                    ws = trace['omega_s_hat']
                    at = [ws[int(round(t / 1e-3)) - 1] for t in times]
                    label = f'x{scale:+g}' if args.mode == 'glitch' else f'seed {seed}'
                    print(f'memory {memory:g} s {name} {label}: omega_s_hat at {times.tolist()} s: '
                          + ' '.join(f'{w:.4g}' for w in at), flush=True)


if __name__ == '__main__':
    main()
