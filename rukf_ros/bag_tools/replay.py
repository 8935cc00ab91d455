"""``rukf-bag replay``: run the friction estimator offline over a recorded run, as fast as possible.

The encoder and torque-command topics are read in one pass and fed to
:class:`~rukf_ros.motor_estimator.friction_estimator.FrictionEstimator` with the rules of the
``rukf_estimator`` node: each encoder sample is estimated with the torque command stamped with the
previous accepted sample (the command applied over the interval); only if the bag holds no such
command, the latest command recorded before the sample is used (counted as unmatched). Core time is the
stamp relative to the first sample since the last reset; duplicated stamps and small steps back are
dropped, a large step back or a gap longer than ``max_gap`` resets the filter, and a non-finite
estimate is dropped and resets it. (Pairing by stamp, not by the recorder's receive order: the
recorder may receive a command after the next sample even when the estimator did not.)

The result is a new bag: every input topic except the estimator's outputs copied as recorded, plus the
new estimates on the same topics, with the stamps of the encoder samples they answer. The command
prints, per estimated quantity, how the new estimates differ from the ones recorded in the bag
(matched by stamp): RMS and largest absolute difference.

On a machine with more than one core, a long replay writes the new bag in a second process while the
estimator runs (:func:`replay`, ``parallel``): the estimates go to it through a pipe in batches of
``BATCH`` samples, and it copies the inputs up to the encoder sample it has no decision for yet. The
bag holds the same messages in the same order as when written afterwards in one process.
"""
import math
import multiprocessing
import os
import shutil
import signal
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
import yaml

from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.settings import read_none

from rukf_ros.cdr import joint_state as jsc
from rukf_ros.bag.errors import BagError
from rukf_ros.bag.reader import BagReader, JointStateSeries
from rukf_ros.bag.types import JOINT_STATE
from rukf_ros.bag.writer import BagWriter

ALPHA_NAMES = ('alpha0', 'alpha1', 'alpha2', 'alpha0_std', 'alpha1_std', 'alpha2_std')
#: Topics the estimator publishes: replaced by the replay, never copied.
ESTIMATOR_OUTPUTS = ('/rukf/state_estimate', '/rukf/friction_parameters', '/rukf/smoothed_window')
#: Encoder samples per batch sent to the writer process (and per progress update).
BATCH = 2000
#: Below this many encoder samples the bag is written in-process (a second process costs ~0.5 s).
PARALLEL_MIN_SAMPLES = 5000
#: Compared quantities: name -> (estimate attribute, recorded topic kind, field, joint name or column)
QUANTITIES = ('theta', 'omega', 'friction_torque', 'alpha0', 'alpha1', 'alpha2')


@dataclass(frozen=True)
class ReplaySettings:
    encoder_topic: str = '/motor/encoder'
    torque_topic: str = '/motor/torque_command'
    estimate_topic: str = '/rukf/state_estimate'
    parameters_topic: str = '/rukf/friction_parameters'
    joint: str = 'motor_joint'
    time_jump_threshold: float = 0.1    # s, as the node's parameter
    max_gap: float = 30.0               # s, as the node's parameter


@dataclass
class ReplayEstimates:
    """The new estimates, one row per accepted encoder sample. Shapes (T,) except ``alpha``,
    ``alpha_std`` (T, 3)."""
    stamp_ns: np.ndarray
    log_time_ns: np.ndarray
    theta: np.ndarray
    omega: np.ndarray
    friction_torque: np.ndarray
    theta_std: np.ndarray
    omega_std: np.ndarray
    friction_std: np.ndarray
    alpha: np.ndarray
    alpha_std: np.ndarray
    encoder_index: np.ndarray   # (T,) position of the answered sample among the encoder messages
    dropped: Counter = field(default_factory=Counter)
    resets: int = 0
    torque_unmatched: int = 0

    def __len__(self):
        return len(self.stamp_ns)

    def quantity(self, name: str) -> np.ndarray:
        if name.startswith('alpha'):
            return self.alpha[:, int(name[-1])]
        return getattr(self, name)

    def quantities(self) -> Dict[str, tuple]:
        """``{quantity: (stamp_ns, values)}``, the form :func:`compare` takes."""
        return {q: (self.stamp_ns, self.quantity(q)) for q in QUANTITIES}


@dataclass
class Difference:
    quantity: str
    matched: int
    rms: float
    max_abs: float
    recorded_rms: float     # scale of the recorded values, to read the difference against


@dataclass
class ReplayReport:
    bag: str
    output: Optional[str]
    config: FrictionEstimatorConfig
    estimates: ReplayEstimates
    differences: List[Difference]
    recorded: int           # recorded estimates found in the bag

    def text(self) -> str:
        e = self.estimates
        c = self.config
        lines = [f'replayed {self.bag}: {len(e)} estimates ({c.estimator}'
                 + (f', h = {c.horizon}' if c.estimator == 'rukf' else '') + f', omega_s = {c.omega_s})',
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


def difference_table(differences: List[Difference], indent: str = '    ') -> List[str]:
    lines = [f'{indent}{"quantity":<16} {"matched":>8} {"RMS diff":>11} {"max |diff|":>11} {"RMS value":>11}']
    for d in differences:
        lines.append(f'{indent}{d.quantity:<16} {d.matched:>8} {d.rms:>11.3e} {d.max_abs:>11.3e} '
                     f'{d.recorded_rms:>11.3e}')
    return lines


def load_estimator_config(path=None, **overrides) -> FrictionEstimatorConfig:
    """Estimator settings from a YAML file, then ``overrides`` (None values ignored).

    The file is either a plain mapping of :class:`FrictionEstimatorConfig` fields or a ROS parameter
    file (``<node>: ros__parameters: {...}``, e.g. config/rukf_estimator.yaml), from which the
    estimator's fields are taken (node-only keys such as ``joint_name`` are ignored; a
    ``measurement_variance`` of 0 means the encoder quantisation variance, as in the node).
    """
    mapping: Dict = {}
    if path is not None:
        try:
            document = yaml.safe_load(Path(path).read_text(encoding='utf8'))
        except OSError as exc:
            raise BagError(path, f'cannot read: {exc.strerror}') from None
        except yaml.YAMLError:
            raise BagError(path, 'not valid YAML') from None
        if isinstance(document, dict) and len(document) == 1:
            (inner,) = document.values()
            if isinstance(inner, dict) and isinstance(inner.get('ros__parameters'), dict):
                document = inner['ros__parameters']
        if not isinstance(document, dict):
            raise BagError(path, 'expected a mapping of estimator settings')
        known = set(FrictionEstimatorConfig.__dataclass_fields__)
        mapping = read_none(FrictionEstimatorConfig, {k: v for k, v in document.items() if k in known})
    mapping.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return FrictionEstimatorConfig.from_mapping(mapping)
    except ValueError as exc:
        raise BagError(path or '<command line>', f'invalid estimator settings: {exc}') from None


def _joint_column(series: JointStateSeries, field_name: str, joint: str, path) -> np.ndarray:
    """Values of ``joint`` in ``field_name``; NaN where a message lacks them."""
    if len(series) == 0:
        raise BagError(path, f'topic {series.topic} holds no messages')
    if joint not in series.name:
        raise BagError(path, f'topic {series.topic} has no joint {joint!r} (names: {list(series.name)})')
    values = getattr(series, field_name)
    index = series.name.index(joint)
    if values.shape[1] <= index:
        raise BagError(path, f'topic {series.topic} carries no {field_name} values')
    return values[:, index]


def run_estimator(encoder: JointStateSeries, torque: JointStateSeries, config: FrictionEstimatorConfig,
                  settings: ReplaySettings = ReplaySettings(), progress=None, *, path='<bag>',
                  sink=None) -> ReplayEstimates:
    """Estimate over the recorded streams with the node's rules (module docstring).

    ``sink(decided, encoder_index (B,), stamp_ns (B,), rows (B, 12))``, if given, receives the new
    estimates every ``BATCH`` events and at the end: every encoder sample before index ``decided`` has
    been estimated (a row) or dropped (none). Row layout: theta, omega, friction_torque, theta_std,
    omega_std, friction_std, alpha0..2, alpha0..2 std."""
    angles = _joint_column(encoder, 'position', settings.joint, path)
    efforts = (_joint_column(torque, 'effort', settings.joint, path) if len(torque)
               else np.zeros(0))
    estimator = FrictionEstimator(config)
    step_values = estimator.step_values
    # Merge the two streams in receive order: torque events update the commands known so far.
    events = np.concatenate([encoder.order, torque.order])
    is_encoder = np.concatenate([np.ones(len(encoder), bool), np.zeros(len(torque), bool)])
    index = np.concatenate([np.arange(len(encoder)), np.arange(len(torque))])
    sequence = np.argsort(events, kind='stable')
    enc_stamps, torque_stamps = encoder.stamp_ns.tolist(), torque.stamp_ns.tolist()
    angle_list, effort_list = angles.tolist(), efforts.tolist()
    rows, kept = [], []
    dropped = Counter()
    # Every recorded command by stamp (the last one wins if a stamp repeats).
    commanded: Dict[int, float] = {s: e for s, e in zip(torque_stamps, effort_list) if math.isfinite(e)}
    latest_torque = 0.0
    previous: Optional[int] = None
    epoch: Optional[int] = None
    resets = unmatched = 0
    jump_ns, gap_ns = settings.time_jump_threshold * 1e9, settings.max_gap * 1e9
    sent = 0      # rows handed to the sink so far
    decided = 0   # encoder samples decided (in receive order, so indices increase)

    def flush():
        nonlocal sent
        if sink is not None:
            k = np.array(kept[sent:], dtype=np.int64)
            sink(decided, k, encoder.stamp_ns[k], np.array(rows[sent:], dtype=float).reshape(len(k), 12))
            sent = len(rows)

    for n, event in enumerate(sequence.tolist()):
        if n % BATCH == 0 and n:
            flush()
            if progress is not None:
                progress(n, len(sequence))
        i = int(index[event])
        if not is_encoder[event]:
            effort = effort_list[i]
            if math.isfinite(effort):
                latest_torque = effort
            else:
                dropped[f'{settings.torque_topic}:non_finite'] += 1
            continue
        decided = i + 1
        stamp, angle = enc_stamps[i], angle_list[i]
        if not math.isfinite(angle):
            dropped[f'{settings.encoder_topic}:non_finite'] += 1
            continue
        if previous is not None:
            step = stamp - previous
            if step == 0:
                dropped[f'{settings.encoder_topic}:duplicate_stamp'] += 1
                continue
            if step < 0 and -step <= jump_ns:
                dropped[f'{settings.encoder_topic}:out_of_order'] += 1
                continue
            if step < 0 or step > gap_ns:
                estimator.reset()
                previous = epoch = None
                resets += 1
        applied = latest_torque
        if previous is not None:
            matched = commanded.get(previous)
            if matched is None:
                unmatched += 1
            else:
                applied = matched
        if epoch is None:
            epoch = stamp
        try:   # step()'s numbers in ESTIMATE_COLUMNS order, the row layout used here
            values = step_values((stamp - epoch) * 1e-9, angle, applied)
        except ValueError:
            dropped[f'{settings.encoder_topic}:rejected_by_filter'] += 1
            continue
        if not all(math.isfinite(v) for v in values):
            dropped[f'{settings.encoder_topic}:non_finite_estimate'] += 1
            estimator.reset()
            previous = epoch = None
            resets += 1
            continue
        previous = stamp
        rows.append(values)
        kept.append(i)
    decided = len(encoder)
    flush()
    if progress is not None:
        progress(len(sequence), len(sequence))
    table = np.array(rows, dtype=float).reshape(len(rows), 12)
    kept = np.array(kept, dtype=np.int64)
    return ReplayEstimates(stamp_ns=encoder.stamp_ns[kept], log_time_ns=encoder.log_time_ns[kept],
                           theta=table[:, 0], omega=table[:, 1], friction_torque=table[:, 2],
                           theta_std=table[:, 3], omega_std=table[:, 4], friction_std=table[:, 5],
                           alpha=table[:, 6:9], alpha_std=table[:, 9:12], encoder_index=kept,
                           dropped=dropped, resets=resets,
                           torque_unmatched=unmatched)


def recorded_quantities(estimate: Optional[JointStateSeries], parameters: Optional[JointStateSeries],
                        joint: str) -> Dict[str, tuple]:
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


def compare(new: Dict[str, tuple], recorded: Dict[str, tuple]) -> List[Difference]:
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


def _check_output(reader: BagReader, output, overwrite: bool) -> Path:
    output = Path(output)
    if output.resolve() == reader.path.resolve() or reader.path.resolve() in output.resolve().parents:
        raise BagError(output, 'the output bag must not be the input bag or inside it')
    if output.exists() and overwrite:
        if not (output / 'metadata.yaml').is_file():
            raise BagError(output, 'exists and is not a bag; refusing to replace it')
        shutil.rmtree(output)
    return output


class _KnownRows:
    """Estimate rows by encoder index, all known up front."""

    def __init__(self, estimates: ReplayEstimates):
        e = estimates
        table = np.column_stack([e.theta, e.omega, e.friction_torque, e.theta_std, e.omega_std,
                                 e.friction_std, e.alpha.reshape(-1, 3), e.alpha_std.reshape(-1, 3)])
        self._rows = dict(zip(e.encoder_index.tolist(), zip(e.stamp_ns.tolist(), table)))

    def get(self, encoder_index: int):
        """``(stamp_ns, row (12,))`` of the estimate answering that encoder sample, or None."""
        return self._rows.pop(encoder_index, None)


class _StreamedRows:
    """Estimate rows arriving through a pipe from :func:`run_estimator`'s sink; :meth:`get` waits for
    the batch that decides the sample."""

    def __init__(self, connection):
        self._connection = connection
        self._decided = 0
        self._rows = {}

    def get(self, encoder_index: int):
        while encoder_index >= self._decided:
            self._decided, index, stamp_ns, table = self._connection.recv()
            self._rows.update(zip(index.tolist(), zip(stamp_ns.tolist(), table)))
        return self._rows.pop(encoder_index, None)


def _write_bag(reader: BagReader, output: Path, rows, settings: ReplaySettings, copy_inputs: bool):
    skip = set(ESTIMATOR_OUTPUTS) | {settings.estimate_topic, settings.parameters_topic}
    estimate_names = [settings.joint, f'{settings.joint}_std']
    with BagWriter(output, custom_data={'replayed_from': str(reader.path)}) as writer:
        ids = {}
        for record in reader.topics:
            if record.name in skip or (not copy_inputs and record.name != settings.encoder_topic):
                continue
            ids[record.name] = writer.add_topic(record.name, record.type, record.offered_qos_profiles,
                                                type_hash=record.type_description_hash or None)
        qos = (reader.metadata.topic(settings.estimate_topic) or reader.metadata.topic(settings.encoder_topic))
        profiles = qos.offered_qos_profiles if qos else ()
        estimate_id = writer.add_topic(settings.estimate_topic, JOINT_STATE, profiles)
        params_id = writer.add_topic(settings.parameters_topic, JOINT_STATE, profiles)
        encode = jsc.encode
        encoder_topic = settings.encoder_topic
        encoder_index = 0
        for topic, log_time, data in reader.messages(list(ids)):
            writer.write(ids[topic], log_time, data)
            if topic != encoder_topic:
                continue
            found = rows.get(encoder_index)
            encoder_index += 1
            if found is None:
                continue
            stamp, r = found
            writer.write(estimate_id, log_time, encode(stamp, estimate_names, (r[0], r[3]), (r[1], r[4]),
                                                       (r[2], r[5])))
            writer.write(params_id, log_time, encode(stamp, ALPHA_NAMES, r[6:12]))
    return output


def write_replay_bag(reader: BagReader, output, estimates: ReplayEstimates, settings: ReplaySettings,
                     *, copy_inputs: bool = True, overwrite: bool = False):
    """The new bag: inputs copied in file order (unless ``copy_inputs`` is False), each new estimate
    written right after the encoder sample it answers."""
    output = _check_output(reader, output, overwrite)
    return _write_bag(reader, output, _KnownRows(estimates), settings, copy_inputs)


def _writer_process(bag: str, output: str, settings: ReplaySettings, copy_inputs: bool, connection,
                    parents_end):
    """Body of the (forked) writer process: write the bag from streamed rows, answer ``('done', None)``
    or ``('error', (path, problem))``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C is the parent's: it stops this process
    parents_end.close()   # so that a parent that dies is an EOF here, not a wait for ever
    try:
        _write_bag(BagReader(bag), Path(output), _StreamedRows(connection), settings, copy_inputs)
        connection.send(('done', None))
    except BagError as exc:
        connection.send(('error', (exc.path, exc.problem)))
    except EOFError:
        pass   # the estimator side gave up; it removes the partial bag
    except Exception as exc:   # noqa: BLE001 -- reported as one line by the parent
        connection.send(('error', (output, f'writing failed: {type(exc).__name__}: {exc}')))
    finally:
        connection.close()


def _estimate_and_write(reader: BagReader, output: Path, encoder, torque, config, settings, progress,
                        copy_inputs: bool) -> ReplayEstimates:
    """:func:`run_estimator` in this process, the bag written by a second one as the rows come."""
    # fork: the child needs nothing but this module and the bag (and spawn would re-run the caller's
    # main module, which a script without a __main__ guard cannot take)
    context = multiprocessing.get_context('fork')
    ours, theirs = context.Pipe()
    worker = context.Process(target=_writer_process, name='rukf-bag-writer', daemon=True,
                             args=(str(reader.path), str(output), settings, copy_inputs, theirs, ours))
    worker.start()
    theirs.close()
    finished = False
    try:
        broken = []

        def sink(decided, index, stamp_ns, table):
            if not broken:
                try:
                    ours.send((decided, index, stamp_ns, table))
                except OSError as exc:   # the writer died: say so once the estimates are done
                    broken.append(exc)
        estimates = run_estimator(encoder, torque, config, settings, progress, path=reader.path, sink=sink)
        try:
            status, detail = ours.recv()
        except EOFError:
            worker.join()
            raise BagError(output, f'the writer process ended without finishing (exit code {worker.exitcode})') \
                from None
        if status == 'error':
            raise BagError(*detail)
        finished = True
        return estimates
    finally:
        ours.close()
        if not finished:
            worker.terminate()
        worker.join()
        if not finished and output.exists():
            shutil.rmtree(output, ignore_errors=True)


def replay(bag, output=None, config: Optional[FrictionEstimatorConfig] = None,
           settings: ReplaySettings = ReplaySettings(), *, copy_inputs: bool = True, overwrite: bool = False,
           progress=None, parallel: Optional[bool] = None) -> ReplayReport:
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
        target = _check_output(reader, output, overwrite)
        estimates = _estimate_and_write(reader, target, encoder, torque, config, settings, progress, copy_inputs)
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
                                   omega_s=args.omega_s)
    settings = ReplaySettings(encoder_topic=args.encoder_topic, torque_topic=args.torque_topic,
                              estimate_topic=args.estimate_topic, parameters_topic=args.parameters_topic)
    output = args.output or str(Path(args.bag).resolve()).rstrip('/') + '_replay'
    if Path(output).exists() and not args.overwrite:
        raise BagError(output, 'exists already (pass --overwrite to replace it)')
    with progress_bar(unit='msg', desc='estimating') as bar:
        def progress(done, total):
            bar.total = total
            bar.update(done - bar.n)
        report = replay(args.bag, output, config, settings, copy_inputs=not args.estimates_only,
                        overwrite=args.overwrite, progress=progress)
    print(report.text())
    return 0
