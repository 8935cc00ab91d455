"""``rukf-bag plot``: PNG figures from a recorded run.

* ``tracking.png``: reference angle, true angle (or the encoder) and the estimate; tracking error.
* ``parameters.png``: the estimated friction parameters with +-2 sigma bands against the true values.
* ``friction.png``: estimated friction torque (+-2 sigma) against the true friction torque, over time
  and against the true velocity (the Stribeck curve).

Each figure is drawn when the bag holds the topics it needs; a bag that allows none is an error. Time
axes are the header stamps (simulated time in a closed-loop run). Long runs are thinned to at most
``MAX_POINTS`` points per line for drawing; nothing is averaged.
"""
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rukf_ros.bag.errors import BagError
from rukf_ros.bag.paths import resolved
from rukf_ros.bag.reader import BagReader, JointStateSeries
from rukf_ros.bag.types import JOINT_STATE
from rukf_ros.dynamics.motor_constants import MOTOR

TOPICS = {
    'encoder': '/motor/encoder',
    'truth': '/motor/true_state',
    'estimate': '/rukf/state_estimate',
    'parameters': '/rukf/friction_parameters',
    'reference': '/controller/reference',
    'torque': '/motor/torque_command',
}
MAX_POINTS = 20000


def _thin(n: int) -> slice:
    return slice(None, None, max(1, n // MAX_POINTS))


def _col(series: JointStateSeries, field: str, joint: str) -> np.ndarray | None:
    if joint not in series.name:
        return None
    values = getattr(series, field)
    index = series.name.index(joint)
    return values[:, index] if values.shape[1] > index else None


def load(bag) -> dict[str, JointStateSeries]:
    """The JointState topics the figures use, as far as the bag has them (wrong types are an error)."""
    reader = BagReader(bag)
    present = [t for t in TOPICS.values() if reader.metadata.topic(t) is not None]
    for topic in present:
        reader.require(topic, JOINT_STATE)
    series = reader.joint_states(present)
    return {key: series[topic] for key, topic in TOPICS.items() if topic in series and len(series[topic])}


def plot_bag(bag, output, true_alpha: Sequence[float] = MOTOR.alpha, joint: str = 'motor_joint') -> list[Path]:
    """Write the PNGs into ``output`` (created); returns their paths."""
    data = load(bag)
    out = _PlotFolder(Path(output))
    _tracking_figure(out, data, joint)
    _parameters_figure(out, data.get('parameters'), true_alpha)
    _friction_figure(out, data.get('estimate'), data.get('truth'), joint)
    if not out.written:
        raise BagError(bag, 'nothing to plot: needs ' + ', '.join(sorted(TOPICS.values()))
                       + ' (JointState, with joint ' + repr(joint) + ')')
    return out.written


class _PlotFolder:
    """Where the figures go (created at the first one); keeps the paths written, in order."""

    def __init__(self, folder: Path):
        import matplotlib
        matplotlib.use('Agg')
        import matplotlib.pyplot as plt
        self.plt = plt
        self.folder = folder
        self.written: list[Path] = []

    def save(self, fig, name):
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / name
        fig.savefig(path, dpi=110)
        self.plt.close(fig)
        self.written.append(path)


def _tracking_figure(out: _PlotFolder, data, joint):
    """``tracking.png``: reference, measured angle (truth, else the encoder) and estimate; the tracking error."""
    reference, truth, encoder, estimate = (data.get(k) for k in ('reference', 'truth', 'encoder', 'estimate'))
    measured = truth if truth is not None else encoder
    if not (reference is not None or (measured is not None and estimate is not None)):
        return
    fig, (ax, ax_err) = out.plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    if reference is not None and _col(reference, 'position', joint) is not None:
        s = _thin(len(reference))
        ax.plot(reference.stamp[s], _col(reference, 'position', joint)[s], label='reference', lw=1)
    if measured is not None and _col(measured, 'position', joint) is not None:
        s = _thin(len(measured))
        ax.plot(measured.stamp[s], _col(measured, 'position', joint)[s],
                label='true angle' if measured is truth else 'encoder', lw=1)
    if estimate is not None and _col(estimate, 'position', joint) is not None:
        s = _thin(len(estimate))
        ax.plot(estimate.stamp[s], _col(estimate, 'position', joint)[s], '--', label='estimate', lw=1)
    ax.set_ylabel('angle (rad)')
    ax.legend(loc='upper right')
    ax.set_title('tracking')
    if reference is not None and measured is not None:
        _tracking_error(ax_err, reference, measured, joint)
    ax_err.set_ylabel('tracking error (rad)')
    ax_err.set_xlabel('time (s)')
    fig.tight_layout()
    out.save(fig, 'tracking.png')


def _tracking_error(ax, reference, measured, joint):
    """Measured minus reference angle at the stamps both have."""
    ref, meas = _col(reference, 'position', joint), _col(measured, 'position', joint)
    if ref is None or meas is None:
        return
    _, i_ref, i_meas = np.intersect1d(reference.stamp_ns, measured.stamp_ns, return_indices=True)
    s = _thin(len(i_ref))
    ax.plot(reference.stamp[i_ref][s], (meas[i_meas] - ref[i_ref])[s], lw=1)


def _parameters_figure(out: _PlotFolder, parameters, true_alpha):
    """``parameters.png``: each estimated alpha with its +-2 sigma band against the true value."""
    if parameters is None:
        return
    fig, axes = out.plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    units = ('N m', 'N m', 'N m s/rad')
    for k, ax in enumerate(axes):
        mean = _col(parameters, 'position', f'alpha{k}')
        std = _col(parameters, 'position', f'alpha{k}_std')
        if mean is None:
            continue
        s = _thin(len(parameters))
        t = parameters.stamp[s]
        ax.plot(t, mean[s], label=f'estimated alpha{k}', lw=1)
        if std is not None:
            ax.fill_between(t, (mean - 2 * std)[s], (mean + 2 * std)[s], alpha=0.25, label='+-2 sigma')
        ax.axhline(true_alpha[k], color='k', ls='--', lw=1, label='true')
        ax.set_ylabel(f'alpha{k} ({units[k]})')
        ax.legend(loc='upper right', fontsize='small')
    axes[0].set_title('friction parameters')
    axes[-1].set_xlabel('time (s)')
    fig.tight_layout()
    out.save(fig, 'parameters.png')


def _friction_figure(out: _PlotFolder, estimate, truth, joint):
    """``friction.png``: the friction torque over time (+-2 sigma) and against the velocity."""
    if estimate is None or _col(estimate, 'effort', joint) is None:
        return
    fig, (ax_t, ax_w) = out.plt.subplots(1, 2, figsize=(12, 4.5))
    f_hat = _col(estimate, 'effort', joint)
    f_std = _col(estimate, 'effort', f'{joint}_std')
    s = _thin(len(estimate))
    ax_t.plot(estimate.stamp[s], f_hat[s], label='estimated', lw=1)
    if f_std is not None:
        ax_t.fill_between(estimate.stamp[s], (f_hat - 2 * f_std)[s], (f_hat + 2 * f_std)[s], alpha=0.25,
                          label='+-2 sigma')
    if truth is not None and _col(truth, 'effort', joint) is not None:
        _true_friction(ax_t, ax_w, estimate, f_hat, truth, joint)
    elif _col(estimate, 'velocity', joint) is not None:
        ax_w.plot(_col(estimate, 'velocity', joint)[s], f_hat[s], '.', ms=1, label='estimated')
        ax_w.set_xlabel('estimated velocity (rad/s)')
    ax_t.set_xlabel('time (s)')
    ax_t.set_ylabel('friction torque (N m)')
    ax_t.legend(loc='upper right')
    ax_t.set_title('friction torque')
    ax_w.set_ylabel('friction torque (N m)')
    ax_w.legend(loc='upper left', markerscale=8)
    ax_w.set_title('friction against velocity')
    fig.tight_layout()
    out.save(fig, 'friction.png')


def _true_friction(ax_t, ax_w, estimate, f_hat, truth, joint):
    """The true friction torque over time, and both true and estimated against the true velocity."""
    st = _thin(len(truth))
    ax_t.plot(truth.stamp[st], _col(truth, 'effort', joint)[st], label='true', lw=1, alpha=0.8)
    omega = _col(truth, 'velocity', joint)
    if omega is None:
        return
    ax_w.plot(omega[st], _col(truth, 'effort', joint)[st], '.', ms=1, label='true')
    _, i_est, i_true = np.intersect1d(estimate.stamp_ns, truth.stamp_ns, return_indices=True)
    se = _thin(len(i_est))
    ax_w.plot(omega[i_true][se], f_hat[i_est][se], '.', ms=1, label='estimated')
    ax_w.set_xlabel('true velocity (rad/s)')


def main_plot(args) -> int:
    """The ``plot`` subcommand."""
    output = args.output or str(resolved(args.bag)).rstrip('/') + '_plots'
    bag_dir = resolved(args.bag)
    if resolved(output) == bag_dir or bag_dir in resolved(output).parents:
        raise BagError(output, 'the figures must not go into the input bag')
    true_alpha = MOTOR.alpha if args.true_alpha is None else args.true_alpha
    for path in plot_bag(args.bag, output, true_alpha=true_alpha):
        print(path)
    return 0
