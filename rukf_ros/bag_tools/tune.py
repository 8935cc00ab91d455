"""``rukf-bag tune``: fit the estimator's noise densities to a recorded run and write a parameter file.

The bag's encoder and torque-command topics are paired exactly as ``replay`` pairs them (the node's input
rules, :mod:`.estimator_run`); the inputs the estimator took -- stamps, angles, applied torques, and where the
rules restarted it -- form the stream :func:`rukf_ros.motor_estimator.tuning.fit_noise` fits on (maximum
likelihood of the innovations; the numerics are ROS-free and documented there). The result is printed with
its 95 % intervals and the NIS consistency before and after, and written as a ROS parameter file for the
estimator node (``rukf_estimator: ros__parameters: ...``, the fitted settings only), e.g.
``--params-file config/rukf_estimator.yaml --params-file <bag>_tuned.yaml``.
"""
import os
from collections.abc import Sequence
from pathlib import Path

import yaml

from rukf_ros.bag.errors import BagError
from rukf_ros.bag.paths import overlaps, resolved
from rukf_ros.bag.reader import BagReader
from rukf_ros.bag.types import JOINT_STATE
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.tuning import DEFAULT_PARAMETERS, NoiseFit, SampleStream, fit_noise

from .estimator_run import ReplaySettings, load_estimator_config, run_estimator

NODE = 'rukf_estimator'


class _RecordingEstimator(FrictionEstimator):
    """A FrictionEstimator that keeps every input it estimated from (and where it was reset)."""

    def __init__(self, config):
        super().__init__(config)
        self.inputs = []
        self.restarts = []

    def step_values(self, stamp, angle, torque):
        values = super().step_values(stamp, angle, torque)
        self.inputs.append((float(stamp), float(angle), float(torque)))
        return values

    def reset(self, x0=None, P0=None):
        super().reset(x0, P0)
        self.restarts.append(len(self.inputs))


def bag_stream(bag, config: FrictionEstimatorConfig, settings: ReplaySettings = ReplaySettings(),
               progress=None) -> SampleStream:
    """The inputs the estimator node would have taken from ``bag`` (raises ``BagError`` for a bag without them)."""
    reader = BagReader(bag)
    reader.require(settings.encoder_topic, JOINT_STATE)
    reader.require(settings.torque_topic, JOINT_STATE)
    series = reader.joint_states([settings.encoder_topic, settings.torque_topic])
    recorder = _RecordingEstimator(config)
    run_estimator(series[settings.encoder_topic], series[settings.torque_topic], config, settings, progress,
                  path=reader.path, estimator=recorder)
    if not recorder.inputs:
        raise BagError(reader.path, f'no encoder sample on {settings.encoder_topic} was estimated from')
    stamps, angles, torques = zip(*recorder.inputs)
    segments = sorted({0, *(r for r in recorder.restarts if 0 < r < len(recorder.inputs))})
    return SampleStream(stamps, angles, torques, tuple(segments))


def parameter_document(fit: NoiseFit, bag) -> str:
    """The parameter file: the fitted settings under ``rukf_estimator: ros__parameters``, the fit as comments."""
    lines = [f'# Noise fitted by `rukf-bag tune` to {bag} (maximum likelihood of the innovations).']
    lines += [f'# {line.strip()}' for line in fit.text().splitlines()]
    lines.append('# Load after the node\'s own file: --params-file config/rukf_estimator.yaml --params-file THIS')
    body = yaml.safe_dump({NODE: {'ros__parameters': fit.parameters()}}, default_flow_style=None, sort_keys=False)
    return '\n'.join(lines) + '\n' + body


def tune(bag, output, config: FrictionEstimatorConfig | None = None, names: Sequence[str] = DEFAULT_PARAMETERS,
         skip_seconds: float = 1.0, settings: ReplaySettings = ReplaySettings(), overwrite: bool = False,
         stream_progress=None, fit_progress=None) -> NoiseFit:
    """Fit on ``bag`` and write the parameter file ``output``; returns the fit."""
    output = Path(output)
    if overlaps(output, bag):
        raise BagError(output, 'is or lies inside the input bag; write the parameter file elsewhere')
    if os.path.lexists(output) and not overwrite:
        raise BagError(output, 'exists already (pass --overwrite to replace it)')
    if output.is_dir():
        raise BagError(output, 'is a directory, not a parameter file')
    config = config or FrictionEstimatorConfig(estimator='ukf')
    stream = bag_stream(bag, config, settings, stream_progress)
    if len(stream) > 1:
        period = (stream.stamps[-1] - stream.stamps[0]) / (len(stream) - 1)
        skip = int(round(skip_seconds / period)) if period > 0 else 0
    else:
        skip = 0
    fit = fit_noise(stream, config, names, skip=min(skip, max(len(stream) - 1, 0)), progress=fit_progress)
    text = parameter_document(fit, bag)
    temporary = output.with_name(output.name + '.part')
    temporary.write_text(text, encoding='utf8')
    os.replace(temporary, output)
    return fit


def main_tune(args, progress_bar) -> int:
    """The ``tune`` subcommand (arguments from :mod:`rukf_ros.bag_tools.cli`)."""
    config = load_estimator_config(args.config, estimator=args.estimator, backend=args.backend)
    settings = ReplaySettings(encoder_topic=args.encoder_topic, torque_topic=args.torque_topic)
    output = args.output or str(resolved(args.bag)).rstrip('/') + '_tuned.yaml'
    with progress_bar(unit='msg', desc='pairing') as bar:
        def stream_progress(done, total):
            bar.total = total
            bar.update(done - bar.n)
        with progress_bar(unit='run', desc='fitting') as fit_bar:
            def fit_progress(runs, log_likelihood):
                fit_bar.update(runs - fit_bar.n)
                fit_bar.set_postfix_str(f'log-likelihood {log_likelihood:.1f}', refresh=False)
            fit = tune(args.bag, output, config, args.fit, args.skip, settings, args.overwrite, stream_progress,
                       fit_progress)
    print(fit.text())
    print(f'  parameters: {output}')
    return 0
