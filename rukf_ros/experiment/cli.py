"""``rukf-experiment``: the paper's Section 4 closed loop, offline (no ROS).

    rukf-experiment run   [--estimator ukf|rukf|irukf] [--horizon 4] [--iterations 2] [--omega-s 2.4]
                          [--alpha-noise-scale 1] [--estimate-omega-s] [--constrain-alpha] [--duration 400]
                          [--alpha-noise-adaptation 0]
                          [--seed 0] [--output runs] [--no-compensation] [--decimate 1]
    rukf-experiment paper [--seeds 5] [--duration 400] [--estimators ukf,rukf,irukf] [--horizon 4]
                          [--iterations 2] [--sensitivity-seeds 0] [--adaptive 0] [--jobs 2]
                          [--output runs/paper] [--report-dir docs/paper_report]
    rukf-experiment report [--output runs/paper] [--report-dir docs/paper_report] [--notes FILE]
    rukf-experiment report-status REPORT [--mark]
    rukf-experiment omega-s [--seeds 5] [--duration 400] [--estimators ukf,rukf,irukf]
                          [--constrained ukf,irukf] [--jobs 2] [--output runs/omega_s]
                          [--report-dir docs/paper_report] [--notes FILE] [--report-only]

Estimators: ``ukf`` the UKF; ``rukf`` the paper's receding-horizon UKF (window k restarts from the
filtered estimate of k - h: h interleaved recursions); ``irukf`` the single-chain iterated window UKF
(``--iterations`` passes per step; 1 is the UKF). ``run`` simulates one configuration and writes
``<output>/<label>.npz`` (the trace, 1-D columns: load with ``dict(np.load(path))`` or
``pandas.DataFrame(dict(np.load(path)))``) and ``<label>.json`` (settings and summary). ``paper`` runs the
estimators, unbiased (``omega_s = 2.4``) and biased (``0.01``), over the given seeds in parallel, plus
(``--sensitivity-seeds N``) the same on seeds 0..N-1 with the alpha process noise x10 and x0.1, and writes
the markdown report with its figures. ``report`` rebuilds the report from the runs a previous ``paper``
saved. ``omega-s`` is the study beyond the paper: omega_s estimated from the biased 0.01 against the two fixed
bases, and the same with ``constrain_alpha``; it reuses the runs already in its output folder (so an interrupted
study resumes) and writes ``omega_s.md`` beside the paper report. ``report-status`` says whether a report stands
for the code here (its runs' commit against this checkout, :mod:`rukf_ros.experiment.provenance`): exit 0
current, 1 stale; ``--mark`` writes (or removes) the stale line in its header. Bad options exit with status 2
and a one-line message.
"""
import os

# The filters' matrices are at most ~20x20: BLAS threads buy nothing there and contend with the
# parallel runs of `paper` (2 workers on a 2-core machine). Must precede the first numpy import.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from rukf_ros.command_line.arguments import (  # noqa: E402
    PlainOneLineParser,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
)
from rukf_ros.dynamics.motor_constants import BIASED_OMEGA_S, MOTOR  # noqa: E402
from rukf_ros.estimation.blas_threads import limit_blas_threads  # noqa: E402
from rukf_ros.motor_estimator.compiled import BACKENDS  # noqa: E402
from rukf_ros.motor_estimator.friction_estimator import ESTIMATORS  # noqa: E402

UNBIASED_OMEGA_S = MOTOR.omega_s


def _estimator_list(text):
    names = tuple(name.strip().lower() for name in text.split(',') if name.strip())
    unknown = [name for name in names if name not in ESTIMATORS]
    if not names or unknown:
        raise argparse.ArgumentTypeError(f'expected a comma-separated subset of {",".join(ESTIMATORS)}, got {text!r}')
    return tuple(dict.fromkeys(names))


def build_parser() -> argparse.ArgumentParser:
    parser = PlainOneLineParser(prog='rukf-experiment', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True, parser_class=PlainOneLineParser,
                                metavar='{run,paper,report,report-status,omega-s}')

    run = sub.add_parser('run', help='one closed-loop run')
    run.add_argument('--estimator', choices=ESTIMATORS, default='rukf', help='filter (default rukf)')
    run.add_argument('--horizon', type=positive_int, default=4, help='window length h (default 4)')
    run.add_argument('--iterations', type=positive_int, default=2,
                     help='irukf passes per step M (default 2)')
    run.add_argument('--alpha-noise-scale', type=positive_float, default=1.0,
                     help='multiply the alpha process noise densities (default 1)')
    run.add_argument('--omega-s', type=positive_float, default=UNBIASED_OMEGA_S,
                     help=f"estimator's Stribeck velocity: {UNBIASED_OMEGA_S} unbiased, "
                          f'{BIASED_OMEGA_S} biased (default {UNBIASED_OMEGA_S})')
    run.add_argument('--estimate-omega-s', action='store_true',
                     help='estimate the Stribeck velocity too, starting from --omega-s (trace column omega_s_hat)')
    run.add_argument('--constrain-alpha', action='store_true', help='keep the friction estimates >= 0')
    run.add_argument('--alpha-noise-adaptation', type=non_negative_float, default=0.0, metavar='TAU',
                     help='scale the alpha process noise to the innovations with time constant TAU s (default 0: '
                          'off)')
    run.add_argument('--duration', type=positive_float, default=400.0, help='simulated seconds (default 400)')
    run.add_argument('--seed', type=non_negative_int, default=0, help='disturbance/encoder seed (default 0)')
    run.add_argument('--output', type=Path, default=Path('runs'), help='output folder (default runs/)')
    run.add_argument('--no-compensation', action='store_true', help='PD only, no friction compensation')
    run.add_argument('--decimate', type=positive_int, default=1,
                     help='keep every N-th sample in the saved trace (default 1: all)')
    run.add_argument('--backend', choices=BACKENDS, default='compiled',
                     help='compiled (numba, the default) or reference (the numpy code it is tested against)')
    run.add_argument('--no-progress', action='store_true', help='no progress bar')

    paper = sub.add_parser('paper', help='UKF vs RUKF, unbiased and biased, over seeds; writes the report')
    paper.add_argument('--seeds', type=positive_int, default=5, help='seeds 0..N-1 (default 5)')
    paper.add_argument('--duration', type=positive_float, default=400.0, help='simulated seconds (default 400)')
    paper.add_argument('--estimators', type=_estimator_list, default=ESTIMATORS,
                       help=f'comma-separated filters (default {",".join(ESTIMATORS)})')
    paper.add_argument('--horizon', type=positive_int, default=4, help='window length h (default 4)')
    paper.add_argument('--iterations', type=positive_int, default=2, help='irukf passes per step (default 2)')
    paper.add_argument('--sensitivity-seeds', type=non_negative_int, default=0,
                       help='also run seeds 0..N-1 with the alpha process noise x10 and x0.1 (default 0: none)')
    paper.add_argument('--adaptive', type=non_negative_float, default=0.0, metavar='TAU',
                       help='also run the iterated RUKF with its alpha process noise adapted to the innovations '
                            '(time constant TAU s) on every seed and basis (default 0: not)')
    paper.add_argument('--jobs', type=positive_int, default=2, help='parallel processes (default 2)')
    paper.add_argument('--output', type=Path, default=Path('runs/paper'), help='trace folder (default runs/paper)')
    paper.add_argument('--report-dir', type=Path, default=Path('docs/paper_report'),
                       help='report folder (default docs/paper_report)')
    paper.add_argument('--decimate', type=positive_int, default=1,
                       help='keep every N-th sample in saved traces (default 1: full rate, so that '
                            '`report` can recompute every metric)')
    paper.add_argument('--no-progress', action='store_true', help='no progress bar')

    report = sub.add_parser('report', help='rebuild the report from saved paper runs')
    report.add_argument('--output', type=Path, default=Path('runs/paper'), help='trace folder (default runs/paper)')
    report.add_argument('--report-dir', type=Path, default=Path('docs/paper_report'),
                        help='report folder (default docs/paper_report)')
    report.add_argument('--notes', type=Path, default=None,
                        help='markdown file put at the top of the report (scope and closing notes)')
    status = sub.add_parser('report-status', help='is a report current for the code here? (exit 0 yes, 1 stale)')
    status.add_argument('report', type=Path, help='the report (e.g. docs/paper_report/report.md)')
    status.add_argument('--mark', action='store_true',
                        help='write the stale line into the report\'s header (remove it when current)')
    study = sub.add_parser('omega-s', help='omega_s estimated online and alpha constrained, against the fixed '
                                           'bases; writes omega_s.md')
    study.add_argument('--seeds', type=positive_int, default=5, help='seeds 0..N-1 (default 5)')
    study.add_argument('--duration', type=positive_float, default=400.0, help='simulated seconds (default 400)')
    study.add_argument('--estimators', type=_estimator_list, default=ESTIMATORS,
                       help=f'comma-separated filters (default {",".join(ESTIMATORS)})')
    study.add_argument('--constrained', type=_estimator_list, default=('ukf', 'irukf'),
                       help='filters also run with constrain_alpha (default ukf,irukf)')
    study.add_argument('--jobs', type=positive_int, default=2, help='parallel processes (default 2)')
    study.add_argument('--output', type=Path, default=Path('runs/omega_s'), help='trace folder (default runs/omega_s)')
    study.add_argument('--report-dir', type=Path, default=Path('docs/paper_report'),
                       help='report folder (default docs/paper_report)')
    study.add_argument('--notes', type=Path, default=None, help='markdown file put at the top of the report')
    study.add_argument('--decimate', type=positive_int, default=10,
                       help='keep every N-th sample in saved traces (default 10: the report needs 10 ms)')
    study.add_argument('--report-only', action='store_true', help='no new runs: report on the saved ones')
    study.add_argument('--no-progress', action='store_true', help='no progress bar')
    return parser


def make_config(estimator='rukf', horizon=4, omega_s=UNBIASED_OMEGA_S, duration=400.0, seed=0,
                compensation=True, iterations=2, alpha_noise_scale=1.0, estimate_omega_s=False,
                constrain_alpha=False, backend='compiled', alpha_noise_adaptation=0.0):
    """A :class:`ClosedLoopConfig` from the CLI's options (report defaults for everything else);
    ``alpha_noise_scale`` multiplies the default alpha process noise densities; with ``estimate_omega_s``
    ``omega_s`` is the initial value of the estimated Stribeck velocity. ``alpha_noise_adaptation`` stays 0
    (off) here although FrictionEstimatorConfig's default is 10 s: the report's runs are labelled by what they
    set (``_ad10`` names an adapted run), so a run without the option must stay the plain filter it names."""
    from rukf_ros.control.law import ControllerGains
    from rukf_ros.experiment.closed_loop import ClosedLoopConfig
    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig
    base = ClosedLoopConfig()
    density = tuple(alpha_noise_scale * q for q in FrictionEstimatorConfig().alpha_noise_density)
    estimator_config = FrictionEstimatorConfig(estimator=estimator, horizon=horizon, iterations=iterations,
                                               omega_s=omega_s, alpha_noise_density=density,
                                               estimate_omega_s=estimate_omega_s, constrain_alpha=constrain_alpha,
                                               backend=backend, alpha_noise_adaptation=alpha_noise_adaptation)
    return base.replace(duration=duration, seed=seed, estimator=estimator_config,
                        gains=ControllerGains(compensation=compensation))


def run_command(config) -> str | None:
    """The ``rukf-experiment run`` line that simulates ``config`` (``--output`` and ``--no-progress`` aside),
    or None when the CLI cannot express it (settings other than :func:`make_config`'s)."""
    from rukf_ros.experiment.closed_loop import alpha_noise_scale
    est = config.estimator
    options = dict(estimator=est.estimator, horizon=est.horizon, omega_s=est.omega_s, duration=config.duration,
                   seed=config.seed, compensation=config.gains.compensation, iterations=est.iterations,
                   alpha_noise_scale=alpha_noise_scale(est), estimate_omega_s=est.estimate_omega_s,
                   constrain_alpha=est.constrain_alpha, backend=est.backend,
                   alpha_noise_adaptation=est.alpha_noise_adaptation)
    if make_config(**options) != config:
        return None
    words = ['rukf-experiment', 'run', '--estimator', est.estimator, '--horizon', str(est.horizon),
             '--iterations', str(est.iterations), '--omega-s', repr(float(est.omega_s)),
             '--alpha-noise-scale', repr(options['alpha_noise_scale']), '--duration', repr(float(config.duration)),
             '--seed', str(config.seed), '--backend', est.backend]
    words += ['--estimate-omega-s'] * est.estimate_omega_s + ['--constrain-alpha'] * est.constrain_alpha
    words += ['--no-compensation'] * (not config.gains.compensation)
    if est.alpha_noise_adaptation:
        words += ['--alpha-noise-adaptation', repr(float(est.alpha_noise_adaptation))]
    return ' '.join(words)


def simulate_and_save(config, output: Path, decimate: int, progress=None) -> dict:
    """Run one configuration, save its trace (decimated) and JSON, return the JSON record: besides the
    summary, the code's commit (``provenance``), the command that reruns it and its ``check`` numbers (the
    start of the run, which a short rerun of the same seed reproduces)."""
    from rukf_ros.experiment.closed_loop import run_closed_loop
    from rukf_ros.experiment.metrics import CHECK_SECONDS, prefix_check, summarize
    from rukf_ros.experiment.provenance import code_version
    trace = run_closed_loop(config, progress=progress)
    summary = summarize(trace, config.true_alpha, initial_alpha=config.estimator.initial_alpha,
                        envelope_hz=config.reference.envelope_hz)
    saved = trace.decimated(decimate)
    saved.meta['summary'] = summary
    saved.meta['decimate'] = decimate
    saved.meta['provenance'] = code_version()
    saved.meta['command'] = run_command(config)
    saved.meta['check'] = prefix_check(trace, min(CHECK_SECONDS, config.duration))
    path = saved.save(Path(output) / trace.meta['label'])
    record = {k: v for k, v in saved.meta.items() if k != 'columns'}
    record['trace'] = str(path)
    return record


def _print_summary(record: dict, out=None):
    out = sys.stdout if out is None else out
    s = record['summary']
    print(f"{record['label']}: rms tracking {s['rms_tracking']:.3e} rad "
          f"(low velocity {s['rms_tracking_low_velocity']:.3e}), "
          f"alpha rms error {', '.join(f'{x:.3e}' for x in s['alpha_rms_error'])}, "
          f"friction rms error {s['friction_rms_error']:.3e} N m, "
          f"wall {record['wall_time']:.1f} s ({record['real_time_factor']:.1f}x real time)", file=out)
    print(f"  trace: {record['trace']}  (+ .json)", file=out)


def _cmd_run(args) -> int:
    config = make_config(args.estimator, args.horizon, args.omega_s, args.duration, args.seed,
                         compensation=not args.no_compensation, iterations=args.iterations,
                         alpha_noise_scale=args.alpha_noise_scale, estimate_omega_s=args.estimate_omega_s,
                         constrain_alpha=args.constrain_alpha, backend=args.backend,
                         alpha_noise_adaptation=args.alpha_noise_adaptation)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm
        bar = tqdm(total=config.steps, unit='sample', unit_scale=True, desc='closed loop', file=sys.stderr)
    try:
        record = simulate_and_save(config, args.output, args.decimate, progress=bar.update if bar else None)
    finally:
        if bar is not None:
            bar.close()
    _print_summary(record)
    return 0


#: Factors of the alpha process noise in the sensitivity runs of ``paper``.
SENSITIVITY_SCALES = (10.0, 0.1)


def paper_configs(seeds: int, duration: float, horizon: int, estimators=ESTIMATORS, iterations: int = 2,
                  sensitivity_seeds: int = 0, adaptive: float = 0.0):
    """The report's grid: estimators x (unbiased, biased) x seeds 0..seeds-1, then the sensitivity runs
    (alpha process noise x10 and x0.1) on seeds 0..sensitivity_seeds-1; with ``adaptive`` (s) > 0 the default
    tuning's seeds also run the iterated RUKF with ``alpha_noise_adaptation = adaptive``. Seed-major, so that
    the runs an interrupted ``paper`` finished are complete sets of paired runs."""
    configs = []
    for scale, count in ((1.0, seeds), *((s, sensitivity_seeds) for s in SENSITIVITY_SCALES)):
        for seed in range(count):
            for omega_s in (UNBIASED_OMEGA_S, BIASED_OMEGA_S):
                for estimator in estimators:
                    configs.append(make_config(estimator, horizon, omega_s, duration, seed, iterations=iterations,
                                               alpha_noise_scale=scale))
                if adaptive and scale == 1.0:
                    configs.append(make_config('irukf', horizon, omega_s, duration, seed, iterations=iterations,
                                               alpha_noise_adaptation=adaptive))
    return configs


_progress_queue = None


def _worker_init(queue):
    global _progress_queue
    _progress_queue = queue
    limit_blas_threads(1)


def _paper_worker(job):
    config, output, decimate = job
    queue = _progress_queue
    return simulate_and_save(config, output, decimate,
                             progress=(lambda n: queue.put(n)) if queue is not None else None)


def _run_parallel(configs, output: Path, decimate: int, jobs: int, progress: bool):
    """Simulate ``configs`` on ``jobs`` processes with one progress bar; their records, in order."""
    work = [(c, output, decimate) for c in configs]
    total = sum(c.steps for c in configs)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=total, unit='sample', unit_scale=True, desc=f'{len(configs)} runs', file=sys.stderr,
                   mininterval=5.0)
    ctx = multiprocessing.get_context('spawn')   # no forked numpy/BLAS state
    queue = ctx.Queue()
    with ctx.Pool(jobs, initializer=_worker_init, initargs=(queue,)) as pool:
        result = pool.map_async(_paper_worker, work, chunksize=1)
        while not result.ready():
            result.wait(0.5)
            while not queue.empty():
                n = queue.get()
                if bar is not None:
                    bar.update(n)
        records = result.get()
    if bar is not None:
        bar.close()
    return records


def _cmd_paper(args) -> int:
    from rukf_ros.experiment.report import write_report
    configs = paper_configs(args.seeds, args.duration, args.horizon, args.estimators, args.iterations,
                            args.sensitivity_seeds, args.adaptive)
    started = time.perf_counter()
    records = _run_parallel(configs, args.output, args.decimate, args.jobs, not args.no_progress)
    elapsed = time.perf_counter() - started
    for record in records:
        _print_summary(record)
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / 'paper_runs.json').write_text(json.dumps(
        {'records': records, 'elapsed': elapsed, 'jobs': args.jobs}, indent=2) + '\n')
    path = write_report(records, args.report_dir, elapsed=elapsed, jobs=args.jobs)
    print(f'report: {path}')
    return 0


def _resummarize(record: dict) -> dict:
    """The record with its summary recomputed from the saved trace (metric definitions may have moved
    on since the runs); unchanged if the trace is gone."""
    from rukf_ros.experiment.metrics import summarize
    from rukf_ros.experiment.traces import Trace, trace_paths
    npz, _ = trace_paths(record.get('trace', ''))
    if not npz.exists():
        return record
    trace = Trace.load(npz)
    c = record['config']
    return dict(record, summary=summarize(trace, c['true_alpha'], initial_alpha=c['estimator']['initial_alpha'],
                                          envelope_hz=c['reference']['envelope_hz']))


def _collect_records(folder: Path):
    """Run records of ``folder``: its ``paper_runs.json`` index if there is one, else every run's own
    ``<label>.json`` beside its trace (so a report can be made from the runs an interrupted ``paper``
    finished). Returns ``(records, elapsed or None, jobs or None)``."""
    index = folder / 'paper_runs.json'
    if index.exists():
        data = json.loads(index.read_text())
        return data['records'], data.get('elapsed'), data.get('jobs')
    records = []
    for meta_path in sorted(folder.glob('*.json')):
        meta = json.loads(meta_path.read_text())
        npz = meta_path.with_name(meta_path.name[:-len('.json')] + '.npz')
        if 'config' in meta and npz.exists():
            record = {k: v for k, v in meta.items() if k != 'columns'}
            record['trace'] = str(npz)
            records.append(record)
    return records, None, None


def _cmd_report(args) -> int:
    from rukf_ros.experiment.report import write_report
    records, elapsed, jobs = _collect_records(args.output)
    if not records:
        print(f'rukf-experiment: error: no runs in {args.output}; run `rukf-experiment paper` first',
              file=sys.stderr)
        return 2
    records = [_resummarize(r) for r in records]
    notes = _read_notes(args.notes)
    path = write_report(records, args.report_dir, elapsed=elapsed, jobs=jobs, notes=notes)
    print(f'report: {path}')
    return 0


def _read_notes(path):
    """The text of ``--notes`` (None without it); a file that cannot be read is a ValueError naming it (main
    prints it as the one-line error, exit status 2)."""
    try:
        return None if path is None else path.read_text()
    except OSError as exc:
        raise ValueError(f'--notes: {exc}') from None


def _cmd_report_status(args) -> int:
    from rukf_ros.experiment.report import mark_report, report_status
    try:
        text = args.report.read_text(encoding='utf8')
    except OSError as exc:
        raise ValueError(f'{args.report}: cannot read: {exc.strerror}') from None
    reason = report_status(text)
    print(f'{args.report}: ' + ('current' if reason is None else f'stale: {reason}'))
    if args.mark:
        marked = mark_report(text, reason)
        if marked != text:
            args.report.write_text(marked, encoding='utf8')
            print(f'{args.report}: header ' + ('marked stale' if reason else 'stale line removed'))
    return 0 if reason is None else 1


def _cmd_omega_s(args) -> int:
    from rukf_ros.experiment.closed_loop import run_label
    from rukf_ros.experiment.omega_s_report import write_omega_s_report
    from rukf_ros.experiment.omega_s_study import study_configs
    notes = _read_notes(args.notes)
    configs = study_configs(args.seeds, args.duration, args.estimators, args.constrained)
    saved = {r['label']: r for r in _collect_records(args.output)[0]}
    wanted = [run_label(c) for c in configs]
    todo = [c for c, label in zip(configs, wanted) if label not in saved]
    started = time.perf_counter()
    if todo and not args.report_only:
        print(f'{len(configs) - len(todo)} of {len(configs)} runs already in {args.output}; running {len(todo)}',
              file=sys.stderr)
        for record in _run_parallel(todo, args.output, args.decimate, args.jobs, not args.no_progress):
            saved[record['label']] = record
            _print_summary(record)
    records = [saved[label] for label in wanted if label in saved]
    if not records:
        print(f'rukf-experiment: error: no runs of the study in {args.output}', file=sys.stderr)
        return 2
    if len(records) < len(wanted):
        print(f'rukf-experiment: note: reporting on {len(records)} of {len(wanted)} runs (--report-only)',
              file=sys.stderr)
    elapsed = time.perf_counter() - started if todo and not args.report_only else None
    path = write_omega_s_report(records, args.report_dir, elapsed=elapsed, jobs=args.jobs if elapsed else None,
                                notes=notes)
    print(f'report: {path}')
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    limit_blas_threads(1)
    try:
        return {'run': _cmd_run, 'paper': _cmd_paper, 'report': _cmd_report, 'report-status': _cmd_report_status,
                'omega-s': _cmd_omega_s}[args.command](args)
    except ValueError as exc:   # a configuration the dataclasses rejected, an unreadable --notes
        print(f'rukf-experiment: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('rukf-experiment: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
