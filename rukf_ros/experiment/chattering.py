"""``rukf-chattering``: the paper's Fig. 1 situation -- explicit Euler chattering around a sliding
surface, beside the Filippov solution of eq. (13).

Two cases, one step size:
- the DC motor with Stribeck friction under ``u = A sin(2 pi f t)``: it sticks whenever the torque is
  below breakaway; naive Euler with sign() bounces across omega = 0 with an amplitude up to eq. (6)'s
  eps_max, the Filippov integrator stays on the surface;
- a planar system ``x1' = -sign(x1) + 0.4 + 0.5 sin(t)``, ``x2' = 1 - 0.5 sign(x1)`` that slides along
  x1 = 0 (the picture of Fig. 1).

    rukf-chattering                          # writes docs/figures/chattering.png
    rukf-chattering --dt 5e-4 --output /tmp/c.png

Prints eps_max and both chattering amplitudes (max |omega| while stuck) and their ratio.
"""
import argparse
import math
import os
import sys
from dataclasses import dataclass

import numpy as np

from rukf_ros.dynamics import (
    DiscontinuitySurface,
    FilippovSystem,
    MotorParameters,
    MotorPlant,
    integrate_fixed_step,
    motor_eps_max,
)

__all__ = ['ChatteringStudy', 'chattering_study', 'planar_sliding_example', 'plot_chattering', 'main']

DEFAULT_OUTPUT = os.path.join('docs', 'figures', 'chattering.png')


@dataclass(frozen=True)
class ChatteringStudy:
    """Motor runs with both integrators. times/torque/theta_*/omega_* (T,); stuck (T,) bool: samples
    at least ``margin`` inside intervals where the motor is stuck; amplitudes: max |omega| there."""

    dt: float
    times: np.ndarray
    torque: np.ndarray
    theta_euler: np.ndarray
    omega_euler: np.ndarray
    theta_filippov: np.ndarray
    omega_filippov: np.ndarray
    stuck: np.ndarray
    eps_max: float
    amplitude_euler: float
    amplitude_filippov: float

    @property
    def ratio(self):
        """Euler amplitude over Filippov amplitude (inf when Filippov does not move at all)."""
        return math.inf if self.amplitude_filippov == 0.0 else self.amplitude_euler / self.amplitude_filippov


def _stuck_interiors(stuck, margin_steps):
    """Shrink every True run of ``stuck`` by margin_steps at both ends."""
    inner = stuck.copy()
    for shift in range(1, margin_steps + 1):
        inner[shift:] &= stuck[:-shift]
        inner[:-shift] &= stuck[shift:]
    inner[:margin_steps] = False
    inner[-margin_steps:] = False
    return inner


def chattering_study(dt=1e-3, t_end=4.0, amplitude=0.8, frequency=0.5, params=MotorParameters(), margin=0.02):
    """Run the motor with naive sign() Euler and with the Filippov integrator (same dt, same torque)."""
    if not (dt > 0 and t_end > 0 and margin >= 0):
        raise ValueError(f'dt, t_end must be positive and margin >= 0, got {dt}, {t_end}, {margin}')
    steps = int(round(t_end / dt))
    times = dt * np.arange(steps + 1)
    torque = amplitude * np.sin(2.0 * np.pi * frequency * times)
    a0, a1, a2 = params.alpha
    J, inv_ws = params.J, 1.0 / params.omega_s
    euler = np.zeros((steps + 1, 2))
    theta = omega = 0.0
    for k in range(steps):                                       # eq. (29) with sign(), explicit Euler
        friction = (a0 + a1 * math.exp(-(omega * inv_ws) ** 2)) * np.sign(omega) + a2 * omega
        theta, omega = theta + dt * omega, omega + dt * (torque[k] - friction) / J
        euler[k + 1] = theta, omega
    plant = MotorPlant(params, substep=dt)
    filippov = np.zeros((steps + 1, 2))
    for k in range(steps):
        filippov[k + 1] = plant.advance(torque[k], dt)
    eps = motor_eps_max(params, dt, amplitude)
    # Stuck: the Filippov state sits in its band while the torque is below breakaway.
    stuck = (np.abs(filippov[:, 1]) < eps) & (np.abs(torque) <= params.static_friction)
    stuck = _stuck_interiors(stuck, max(1, int(round(margin / dt))))
    if not stuck.any():
        raise ValueError('the motor never sticks in this run; lower the torque amplitude')
    return ChatteringStudy(dt, times, torque, euler[:, 0], euler[:, 1], filippov[:, 0], filippov[:, 1], stuck,
                           eps, float(np.abs(euler[stuck, 1]).max()), float(np.abs(filippov[stuck, 1]).max()))


def planar_sliding_example(dt=1e-2, t_end=2.0):
    """Fig. 1 in the plane: sliding along x1 = 0. Returns (times, euler (T,2), filippov (T,2))."""
    def f_orig(X, t, u):                                         # x1 < 0 side
        return np.stack([np.full(X.shape[1], 1.4 + 0.5 * math.sin(t)), np.full(X.shape[1], 1.5)])

    def gradient(X):
        g = np.zeros_like(X)
        g[0] = 1.0
        return g
    surface = DiscontinuitySurface(sigma=lambda X: X[0].copy(), gradient=gradient,
                                   jump=lambda X, t, u: np.stack([np.full(X.shape[1], -2.0),
                                                                  np.full(X.shape[1], -1.0)]), name='x1 = 0')
    system = FilippovSystem(f_orig, [surface], dt)
    steps = int(round(t_end / dt))
    x0 = [-0.25, 0.0]
    times, filippov = integrate_fixed_step(system, x0, 0.0, dt, steps)
    _, euler = integrate_fixed_step(system.discontinuous_field, x0, 0.0, dt, steps)
    return times, euler, filippov


def plot_chattering(study, path, planar=None):
    """Draw the figure to ``path`` (PNG)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    ax.plot(study.times, study.omega_euler, color='tab:red', lw=0.8, label='Euler with sign()')
    ax.plot(study.times, study.omega_filippov, color='tab:blue', lw=1.2, label='Filippov, eq. (13)')
    ax.set(xlabel='t (s)', ylabel='omega (rad/s)', title=f'motor, u = A sin(2 pi f t), dt = {study.dt:g} s')
    ax.legend(loc='upper right', fontsize=8)

    ax = axes[1]
    # Zoom on the first time the motor comes to a stop from slipping (not the rest it starts from).
    runs = np.flatnonzero(np.diff(study.stuck.astype(int)) == 1) + 1
    start = runs[1] if runs.size > 1 else runs[0] if runs.size else int(np.flatnonzero(study.stuck)[0])
    window = slice(max(0, start - int(0.05 / study.dt)), start + int(0.08 / study.dt))
    t = study.times[window]
    ax.axhspan(-study.eps_max, study.eps_max, color='0.9', label=f'eq. (6) band, eps_max = {study.eps_max:.3g}')
    ax.step(t, study.omega_euler[window], where='post', color='tab:red', lw=0.8,
            label=f'Euler: amplitude {study.amplitude_euler:.3g}')
    ax.plot(t, study.omega_filippov[window], color='tab:blue', lw=1.5,
            label=f'Filippov: amplitude {study.amplitude_filippov:.2g}')
    ax.set(xlabel='t (s)', ylabel='omega (rad/s)', title='zoom: coming to a stop, then stuck',
           ylim=(-2.0 * study.eps_max, 2.0 * study.eps_max))
    ax.legend(loc='upper right', fontsize=8)

    ax = axes[2]
    if planar is not None:
        _, euler, filippov = planar
        ax.plot(euler[:, 0], euler[:, 1], '.-', color='tab:red', lw=0.6, ms=3, label='Euler with sign()')
        ax.plot(filippov[:, 0], filippov[:, 1], '.-', color='tab:blue', lw=1.0, ms=3, label='Filippov')
        ax.axvline(0.0, color='k', lw=0.8, ls='--')
        ax.set(xlabel='x1', ylabel='x2', title='Fig. 1: orbit along the sliding surface x1 = 0')
        ax.legend(loc='lower right', fontsize=8)
    fig.tight_layout()
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    parser = argparse.ArgumentParser(prog='rukf-chattering', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--output', default=DEFAULT_OUTPUT, help=f'PNG to write (default {DEFAULT_OUTPUT})')
    parser.add_argument('--dt', type=float, default=1e-3, help='integration step (s), default 1e-3')
    parser.add_argument('--t-end', type=float, default=4.0, help='run length (s), default 4')
    parser.add_argument('--amplitude', type=float, default=0.8, help='torque amplitude (N m), default 0.8')
    parser.add_argument('--no-plot', action='store_true', help='print the figures only')
    args = parser.parse_args(argv)
    try:
        study = chattering_study(dt=args.dt, t_end=args.t_end, amplitude=args.amplitude)
    except ValueError as exc:
        parser.error(str(exc))
    print(f'dt = {study.dt:g} s, torque amplitude {args.amplitude:g} N m, breakaway '
          f'{MotorParameters().static_friction:g} N m')
    print(f'eps_max (eq. 6)               = {study.eps_max:.6g} rad/s')
    print(f'chattering amplitude, Euler    = {study.amplitude_euler:.6g} rad/s')
    print(f'chattering amplitude, Filippov = {study.amplitude_filippov:.6g} rad/s')
    note = ' (Filippov stays exactly on omega = 0)' if study.amplitude_filippov == 0.0 else ''
    print(f'ratio Euler / Filippov         = {study.ratio:.3g}{note}')
    if not args.no_plot:
        plot_chattering(study, args.output, planar_sliding_example())
        print(f'figure: {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
