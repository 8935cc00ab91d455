"""``rukf-bag replay``: run the friction estimator offline over a recorded run, as fast as possible.

The encoder and torque-command topics are read in one pass and fed through the estimator node's input
rules (:mod:`rukf_ros.motor_estimator.input_rules`, the same object the node uses; the run is
:mod:`.estimator_run`). The result is a new bag (:mod:`.replay_writer`): every input topic except the
estimator's outputs copied as recorded, plus the new estimates on the same topics, with the stamps of the
encoder samples they answer. The command prints, per estimated quantity, how the new estimates differ from
the ones recorded in the bag, matched by stamp (:mod:`.comparison`): RMS and largest absolute difference.

On a machine with more than one core, a long replay writes the new bag in a second process while the
estimator runs (:func:`replay`, ``parallel``).
"""
import os
from dataclasses import dataclass

from rukf_ros.bag.errors import BagError
from rukf_ros.bag.paths import resolved
from rukf_ros.bag.reader import BagReader
from rukf_ros.bag.types import JOINT_STATE
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig

from .comparison import QUANTITIES, Difference, compare, difference_table, recorded_quantities  # noqa: F401
from .estimator_run import BATCH, ReplayEstimates, ReplaySettings, _joint_column, load_estimator_config, run_estimator  # noqa: F401
from .replay_writer import ALPHA_NAMES, ESTIMATOR_OUTPUTS, check_output, estimate_and_write, write_replay_bag  # noqa: F401

#: Below this many encoder samples the bag is written in-process (a second process costs ~0.5 s).
PARALLEL_MIN_SAMPLES = 5000


@dataclass
class ReplayReport:
    bag: str
    output: str | None
    config: FrictionEstimatorConfig
    estimates: ReplayEstimates
    differences: list[Difference]
    recorded: int           # recorded estimates found in the bag

    def text(self) -> str:
        e = self.estimates
        c = self.config
        lines = [f'replayed {self.bag}: {len(e)} estimates ({c.estimator}'
                 + (f', h = {c.horizon}' if c.estimator in ('rukf', 'irukf') else '')
                 + (f', M = {c.iterations}' if c.estimator == 'irukf' else '') + f', omega_s = {c.omega_s})',
                 f'  dropped: {dict(e.dropped) or "none"}, resets: {e.resets}, '
                 f'samples without the command of the previous stamp: {e.torque_unmatched}']
        if self.output:
            lines.append(f'  new bag: {self.output}')
        if not self.differences:
            lines.append('  the bag holds no recorded estimates to compare with')
            return '\n'.join(lines)
        lines.append(f'  difference from the {self.recorded} recorded estimates (matched by stamp):')
        lines += difference_table(self.differences)
        return '\n'.join(lines)


def replay(bag, output=None, config: FrictionEstimatorConfig | None = None,
           settings: ReplaySettings = ReplaySettings(), *, copy_inputs: bool = True, overwrite: bool = False,
           progress=None, parallel: bool | None = None) -> ReplayReport:
    """Replay ``bag`` (see module docstring); ``output=None`` skips writing the new bag.

    ``parallel``: write the bag in a second process while estimating (None: when there are at least
    ``PARALLEL_MIN_SAMPLES`` encoder samples and more than one CPU is usable)."""
    reader = BagReader(bag)
    reader.require(settings.encoder_topic, JOINT_STATE)
    reader.require(settings.torque_topic, JOINT_STATE)
    optional = [t for t in (settings.estimate_topic, settings.parameters_topic)
                if reader.metadata.topic(t) is not None]
    for topic in optional:
        reader.require(topic, JOINT_STATE)
    series = reader.joint_states([settings.encoder_topic, settings.torque_topic, *optional])
    config = config or FrictionEstimatorConfig()
    encoder, torque = series[settings.encoder_topic], series[settings.torque_topic]
    if parallel is None:
        parallel = len(encoder) >= PARALLEL_MIN_SAMPLES and len(os.sched_getaffinity(0)) > 1
    written = None
    if output is not None and parallel:
        # Column checks first: the estimator must not fail after the writer has started.
        _joint_column(encoder, 'position', settings.joint, reader.path)
        if len(torque):
            _joint_column(torque, 'effort', settings.joint, reader.path)
        target = check_output(reader, output, overwrite)
        estimates = estimate_and_write(reader, target, encoder, torque, config, settings, progress, copy_inputs)
        written = str(target)
    else:
        estimates = run_estimator(encoder, torque, config, settings, progress, path=reader.path)
    recorded = recorded_quantities(series.get(settings.estimate_topic), series.get(settings.parameters_topic),
                                   settings.joint)
    differences = compare(estimates.quantities(), recorded)
    if output is not None and not parallel:
        written = str(write_replay_bag(reader, output, estimates, settings, copy_inputs=copy_inputs,
                                       overwrite=overwrite))
    recorded_count = len(series[settings.estimate_topic]) if settings.estimate_topic in series else 0
    return ReplayReport(bag=str(reader.path), output=written, config=config, estimates=estimates,
                        differences=differences, recorded=recorded_count)


def main_replay(args, progress_bar) -> int:
    """The ``replay`` subcommand (arguments from :mod:`rukf_ros.bag_tools.cli`)."""
    config = load_estimator_config(args.config, estimator=args.estimator, horizon=args.horizon,
                                   omega_s=args.omega_s, backend=args.backend)
    settings = ReplaySettings(encoder_topic=args.encoder_topic, torque_topic=args.torque_topic,
                              estimate_topic=args.estimate_topic, parameters_topic=args.parameters_topic)
    output = args.output or str(resolved(args.bag)).rstrip('/') + '_replay'
    if os.path.lexists(output) and not args.overwrite:
        raise BagError(output, 'exists already (pass --overwrite to replace it)')
    with progress_bar(unit='msg', desc='estimating') as bar:
        def progress(done, total):
            bar.total = total
            bar.update(done - bar.n)
        report = replay(args.bag, output, config, settings, copy_inputs=not args.estimates_only,
                        overwrite=args.overwrite, progress=progress)
    print(report.text())
    return 0
