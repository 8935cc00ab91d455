"""The estimator run of ``rukf-bag replay``: the recorded encoder and torque-command streams through
:class:`~rukf_ros.motor_estimator.input_rules.InputRules` (the estimator node's rules, the same code).

The two topics are merged in receive order (the recorder's); torque events make their command the latest
one. Pairing is by stamp, not by the recorder's receive order (the recorder may receive a command after
the next sample even when the estimator did not): every recorded command is known to the rules up front,
so sample k gets the command stamped with the previous sample the filter used whenever the bag holds it.
"""
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from rukf_ros.bag.errors import BagError
from rukf_ros.bag.reader import JointStateSeries
from rukf_ros.control.supervisor import TIME_JUMP_THRESHOLD
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.input_rules import MAX_GAP, InputRules, InputRuleSettings
from rukf_ros.settings import read_none

from .comparison import QUANTITIES

#: Encoder samples per batch handed to a sink (and per progress update).
BATCH = 2000


@dataclass(frozen=True)
class ReplaySettings:
    encoder_topic: str = '/motor/encoder'
    torque_topic: str = '/motor/torque_command'
    estimate_topic: str = '/rukf/state_estimate'
    parameters_topic: str = '/rukf/friction_parameters'
    joint: str = 'motor_joint'
    time_jump_threshold: float = TIME_JUMP_THRESHOLD    # s, as the node's parameter
    max_gap: float = MAX_GAP                           # s, as the node's parameter
    torque_source: str = 'auto'         # as the node's parameter: effort, command, or effort where recorded

    def rules(self) -> InputRuleSettings:
        """The input rules' settings (every recorded command is kept for pairing)."""
        return InputRuleSettings(time_jump_threshold=self.time_jump_threshold, max_gap=self.max_gap,
                                 torque_history=None)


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
    reset_causes: Counter = field(default_factory=Counter)
    samples_missed: int = 0

    def __len__(self):
        return len(self.stamp_ns)

    def quantity(self, name: str) -> np.ndarray:
        if name.startswith('alpha'):
            return self.alpha[:, int(name[-1])]
        return getattr(self, name)

    def quantities(self) -> dict[str, tuple]:
        """``{quantity: (stamp_ns, values)}``, the form :func:`compare` takes."""
        return {q: (self.stamp_ns, self.quantity(q)) for q in QUANTITIES}


def load_estimator_config(path=None, **overrides) -> FrictionEstimatorConfig:
    """Estimator settings from a YAML file, then ``overrides`` (None values ignored).

    The file is either a plain mapping of :class:`FrictionEstimatorConfig` fields or a ROS parameter
    file (``<node>: ros__parameters: {...}``, e.g. config/rukf_estimator.yaml), from which the
    estimator's fields are taken (node-only keys such as ``joint_name`` are ignored; a
    ``measurement_variance`` of 0 means the encoder quantisation variance, as in the node).
    """
    mapping: dict = {}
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


def _applied_torques(encoder: JointStateSeries, settings: ReplaySettings, path) -> list:
    """Per encoder sample, the torque its drive reported applying (effort), or None to pair with a command."""
    if settings.torque_source == 'command':
        return [None] * len(encoder)
    index = encoder.name.index(settings.joint)
    has_effort = encoder.effort.shape[1] > index
    if settings.torque_source == 'effort':
        if not has_effort:
            raise BagError(path, f'topic {encoder.topic} carries no effort values (torque_source effort)')
        return encoder.effort[:, index].tolist()
    if not has_effort:
        return [None] * len(encoder)
    return [None if v != v else v for v in encoder.effort[:, index].tolist()]   # NaN: that message had none


def run_estimator(encoder: JointStateSeries, torque: JointStateSeries, config: FrictionEstimatorConfig,
                  settings: ReplaySettings = ReplaySettings(), progress=None, *, path='<bag>',
                  sink=None, estimator: FrictionEstimator | None = None) -> ReplayEstimates:
    """Estimate over the recorded streams with the node's rules (module docstring); ``estimator``: the one
    to feed (default a new ``FrictionEstimator(config)``; ``rukf-bag tune`` passes one that records its inputs).

    ``sink(decided, encoder_index (B,), stamp_ns (B,), rows (B, 12))``, if given, receives the new
    estimates every ``BATCH`` events and at the end: every encoder sample before index ``decided`` has
    been estimated (a row) or dropped (none). Row layout: ``ESTIMATE_COLUMNS`` (theta, omega,
    friction_torque, theta_std, omega_std, friction_std, alpha0..2, alpha0..2 std)."""
    angles = _joint_column(encoder, 'position', settings.joint, path)
    applied_list = _applied_torques(encoder, settings, path)
    efforts = (_joint_column(torque, 'effort', settings.joint, path) if len(torque)
               else np.zeros(0))
    rules = InputRules(estimator if estimator is not None else FrictionEstimator(config), settings.rules())
    # Merge the two streams in receive order: torque events update the latest command.
    events = np.concatenate([encoder.order, torque.order])
    is_encoder = np.concatenate([np.ones(len(encoder), bool), np.zeros(len(torque), bool)]).tolist()
    index = np.concatenate([np.arange(len(encoder)), np.arange(len(torque))]).tolist()
    sequence = np.argsort(events, kind='stable').tolist()
    enc_stamps, torque_stamps = encoder.stamp_ns.tolist(), torque.stamp_ns.tolist()
    angle_list, effort_list = angles.tolist(), efforts.tolist()
    torque_dropped = Counter()
    for stamp, effort in zip(torque_stamps, effort_list):   # every recorded command by stamp (last wins)
        rules.torque(stamp, effort, latest=False)
    rows, kept = [], []
    sent = 0      # rows handed to the sink so far
    decided = 0   # encoder samples decided (in receive order, so indices increase)

    def flush():
        nonlocal sent
        if sink is not None:
            k = np.array(kept[sent:], dtype=np.int64)
            sink(decided, k, encoder.stamp_ns[k], np.array(rows[sent:], dtype=float).reshape(len(k), 12))
            sent = len(rows)

    sample, set_torque = rules.sample, rules.torque
    for n, event in enumerate(sequence):
        if n % BATCH == 0 and n:
            flush()
            if progress is not None:
                progress(n, len(sequence))
        i = index[event]
        if not is_encoder[event]:
            refused = set_torque(torque_stamps[i], effort_list[i], store=False)   # stored up front
            if refused is not None:
                torque_dropped[refused] += 1
            continue
        for estimate in sample(enc_stamps[i], angle_list[i], i, applied_list[i]):
            rows.append(estimate.values)
            kept.append(estimate.tag)
        held = rules.held_tag
        decided = i + 1 if held is None else held
    decided = len(encoder)
    flush()
    if progress is not None:
        progress(len(sequence), len(sequence))
    table = np.array(rows, dtype=float).reshape(len(rows), 12)
    kept = np.array(kept, dtype=np.int64)
    dropped = Counter({f'{settings.encoder_topic}:{reason}': n for reason, n in rules.dropped.items()})
    dropped.update({f'{settings.torque_topic}:{reason}': n for reason, n in torque_dropped.items()})
    return ReplayEstimates(stamp_ns=encoder.stamp_ns[kept], log_time_ns=encoder.log_time_ns[kept],
                           theta=table[:, 0], omega=table[:, 1], friction_torque=table[:, 2],
                           theta_std=table[:, 3], omega_std=table[:, 4], friction_std=table[:, 5],
                           alpha=table[:, 6:9], alpha_std=table[:, 9:12], encoder_index=kept,
                           dropped=dropped, resets=sum(rules.resets.values()),
                           torque_unmatched=rules.torque_unmatched, reset_causes=Counter(rules.resets),
                           samples_missed=rules.samples_missed)
