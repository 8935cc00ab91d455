"""The omega_s bound trap (issue 23 item 6, issue 24 item 4): omega_s_hat of 40 s closed loops with omega_s
estimated, with and without log_omega_s_memory.

    python -m benchmarks.omega_s_trap glitch --estimators ukf,irukf --memory 0 10
    python -m benchmarks.omega_s_trap biased --estimators ukf,rukf --seeds 0,1,2,3,4,5 --memory 0 10

    python -m benchmarks.omega_s_trap glitch --estimators ukf,irukf --memory 10 --rules
    python -m benchmarks.omega_s_trap screen --seeds 10 --duration 60 --output runs/omega_s_screen --jobs 2
    python -m benchmarks.omega_s_trap screen --first-seed 10 --seeds 20 --duration 60 --output runs/omega_s_screen

``glitch``: the effort the estimator is fed is scaled (x-1, x3) for 2 s from t = 10 s, true omega_s 2.4, started at
2.4; ``biased``: started at 0.01, no glitch. Prints omega_s_hat at a few times. ``--rules``: each sample through
the estimator node's input rules (NIS gate, ``lost`` resets and re-initialisation), as the node runs it.
``screen``: the omega_s study's "estimated" runs alone (biased start, every filter, seeds 0..N-1 or from
``--first-seed``; the study's own
run files, so that ``rukf-experiment omega-s --output`` the same folder reuses them), runs the ones not saved yet
and prints, per filter, how many seeds end at a bound and when omega_s_hat first comes within 10 % of 2.4.
"""
import argparse
import json
from pathlib import Path

import numpy as np

import rukf_ros.experiment.closed_loop as closed_loop
from rukf_ros.experiment.cli import make_config
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator


def _glitched(scale, start=10.0, length=2.0):
    class Glitched(FrictionEstimator):
        def step(self, stamp, angle, torque):
            return super().step(stamp, angle, scale * torque if start <= stamp < start + length else torque)
    return Glitched


def _ruled(scale, start=10.0, length=2.0):
    """The estimator node's path: every sample through the input rules (NIS gate, ``lost`` resets), the effort
    the drive reports (glitched) given as the torque applied."""
    from types import SimpleNamespace

    from rukf_ros.motor_estimator.input_rules import InputRules

    class Ruled:
        def __init__(self, config):
            self.inner = FrictionEstimator(config)
            self.rules = InputRules(self.inner)
            self.last = None

        @property
        def filter(self):
            return self.inner.filter

        def step(self, stamp, angle, torque):
            torque = scale * torque if start <= stamp < start + length else torque
            out = self.rules.sample(int(round(stamp * 1e9)), angle, applied=torque)
            if out:
                v = out[-1].values
                omega_s, omega_s_std = self.inner.omega_s_estimate()
                self.last = SimpleNamespace(theta=v[0], omega=v[1], friction_torque=v[2], theta_std=v[3],
                                            omega_std=v[4], friction_std=v[5], alpha=np.array(v[6:9]),
                                            alpha_std=np.array(v[9:12]), nis=out[-1].nis, omega_s=omega_s,
                                            omega_s_std=omega_s_std)
            return self.last      # a dropped sample: the controller keeps the last estimate
    return Ruled


def run(estimator, omega_s, duration, seed, memory, scale=1.0, rules=False):
    config = make_config(estimator, omega_s=omega_s, duration=duration, seed=seed, estimate_omega_s=True)
    config = config.replace(estimator=config.estimator.replace(log_omega_s_memory=memory))
    original = closed_loop.FrictionEstimator
    closed_loop.FrictionEstimator = (_ruled if rules else _glitched)(scale)
    try:
        return closed_loop.run_closed_loop(config)
    finally:
        closed_loop.FrictionEstimator = original


def screen(seeds, duration, output: Path, jobs, first_seed=0):
    """Run the missing "estimated" runs of seeds first_seed..first_seed+seeds-1 into ``output``; print the
    per-filter summary."""
    from rukf_ros.experiment import cli
    from rukf_ros.experiment.closed_loop import run_label
    output.mkdir(parents=True, exist_ok=True)
    configs = [make_config(e, 4, 0.01, duration, s, iterations=2, estimate_omega_s=True)
               for e in ('ukf', 'rukf', 'irukf') for s in range(first_seed, first_seed + seeds)]
    todo = [c for c in configs if not (output / (run_label(c) + '.json')).exists()]
    if todo:
        cli._run_parallel(todo, output, 10, jobs, False)
    for name in ('ukf', 'rukf', 'irukf'):
        rows = []
        for seed in range(first_seed, first_seed + seeds):
            label = run_label(make_config(name, 4, 0.01, duration, seed, iterations=2, estimate_omega_s=True))
            meta = json.loads((output / (label + '.json')).read_text())
            data = np.load(output / (label + '.npz'))
            t, ws, a1 = data['t'], data['omega_s_hat'], data['alpha1_hat']
            last = t >= t[-1] - 10.0
            inband = np.abs(ws / 2.4 - 1.0) <= 0.1
            first = float(t[np.argmax(inband)]) if inband.any() else float('nan')
            at_bound = bool(np.all(ws[last] <= 1.5e-3) or np.all(ws[last] >= 100 / 1.5))
            rows.append((seed, float(np.median(ws[last])), first, float(inband[last].mean()), float(a1[last].mean()),
                         at_bound, meta['provenance']['commit'][:10]))
        firsts = np.array([r[2] for r in rows])
        reached = firsts[np.isfinite(firsts)]
        print(f'{name}: {len(rows)} seeds, at a bound over the last 10 s: {sum(r[5] for r in rows)}, never within '
              f'10 %: {int(np.isnan(firsts).sum())}; first within 10 %: ' + (
                  f'{reached.mean():.1f} +- {reached.std(ddof=1) if reached.size > 1 else 0.0:.1f} s, '
                  f'max {reached.max():.1f} s' if reached.size else 'never'))
        for seed, final, first, share, alpha1, at_bound, commit in rows:
            print(f'  seed {seed}: omega_s_hat (median, last 10 s) {final:.4g}, first within 10 % {first:.1f} s, '
                  f'within 10 % over the last 10 s {100 * share:.0f} %, alpha1_hat {alpha1:.3f}'
                  + (', AT A BOUND' if at_bound else '') + f' (commit {commit})')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('mode', choices=('glitch', 'biased', 'screen'))
    parser.add_argument('--estimators', default='ukf,irukf')
    parser.add_argument('--seeds', default='0')
    parser.add_argument('--duration', type=float, default=40.0)
    parser.add_argument('--memory', type=float, nargs='+', default=[0.0, 10.0])
    parser.add_argument('--rules', action='store_true', help='glitch, biased: through the input rules, as the node')
    parser.add_argument('--output', type=Path, default=Path('runs/omega_s_screen'), help='screen: run folder')
    parser.add_argument('--jobs', type=int, default=2, help='screen: parallel processes')
    parser.add_argument('--first-seed', type=int, default=0, help='screen: the first seed (seeds N..N+seeds-1)')
    args = parser.parse_args(argv)
    if args.mode == 'screen':
        screen(int(args.seeds) if ',' not in args.seeds else len(args.seeds.split(',')), args.duration, args.output,
               args.jobs, args.first_seed)
        return
    times = np.array([10, 12, 14, 17, 22, 30, 40, 50, 60, 80]) if args.mode == 'glitch' else np.linspace(5, 40, 8)
    times = times[times <= args.duration]
    for memory in args.memory:
        for name in args.estimators.split(','):
            for seed in (int(s) for s in args.seeds.split(',')):
                for scale in ((-1.0, 3.0) if args.mode == 'glitch' else (1.0,)):
                    trace = run(name, 2.4 if args.mode == 'glitch' else 0.01, args.duration, seed, memory, scale,
                                args.rules)
                    ws = trace['omega_s_hat']
                    at = [ws[int(round(t / 1e-3)) - 1] for t in times]
                    label = f'x{scale:+g}' if args.mode == 'glitch' else f'seed {seed}'
                    print(f'memory {memory:g} s {name} {label}: omega_s_hat at {times.tolist()} s: '
                          + ' '.join(f'{w:.4g}' for w in at), flush=True)


if __name__ == '__main__':
    main()
