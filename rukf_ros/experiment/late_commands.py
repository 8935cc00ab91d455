"""The closed loop with late torque commands: which torque should the estimator be told of?

A real drive applies the last command that reached it; a command that arrives late is applied late (or
never). This simulation runs the plant, the encoder, the estimator through its input rules and the control
law, with each command delayed by ``1..max_delay`` samples with probability ``late_probability`` (a busy
controller). The estimator is told the torque either

- ``'effort'``: as the drive reports it, the torque it applied over the interval before each sample (the
  effort field of motor_sim's encoder JointState), or
- ``'command'``: by pairing each sample with the command stamped at the previous one (what the node does
  with ``torque_source: command``), which a late command makes wrong: that command was not applied.

numpy only; used by the test suite and ``python -m benchmarks.run late_commands``.
"""
from dataclasses import dataclass

import numpy as np

from rukf_ros.control.law import ControllerGains, FrictionCompensatingPD
from rukf_ros.control.reference import PaperReference
from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.dynamics.motor_constants import MOTOR
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig
from rukf_ros.motor_estimator.input_rules import InputRules

TRUE_ALPHA = MOTOR.alpha


@dataclass(frozen=True)
class LateCommandResult:
    tracking_rms: float          # rad, theta - theta_r over the run
    alpha_final: tuple           # the estimate at the end
    alpha_error: float           # largest |alpha_hat - alpha| / alpha at the end
    late_fraction: float         # commands that were late
    max_abs_angle: float         # rad: did the motor run off?


def run_late_commands(torque_source: str, duration: float = 20.0, late_probability: float = 0.5,
                      max_delay: int = 3, seed: int = 0, estimator: str = 'ukf', dt: float = 1e-3,
                      disturbance_std: float = 0.005) -> LateCommandResult:
    """Simulate ``duration`` s; see the module docstring. ``torque_source``: 'effort' or 'command'."""
    if torque_source not in ('effort', 'command'):
        raise ValueError(f"torque_source must be 'effort' or 'command', got {torque_source!r}")
    rng = np.random.default_rng(seed)
    steps = int(round(duration / dt))
    plant = MotorPlant(MotorParameters(J=MOTOR.J, alpha=TRUE_ALPHA, omega_s=MOTOR.omega_s), substep=1e-4)
    encoder = Encoder(counts_per_rev=MOTOR.counts_per_rev)
    rules = InputRules(FrictionEstimator(FrictionEstimatorConfig(estimator=estimator, dt=dt)))
    law = FrictionCompensatingPD(ControllerGains(), J=MOTOR.J, omega_s=MOTOR.omega_s)
    reference = PaperReference().evaluate(np.arange(steps) * dt)
    delays = np.where(rng.random(steps) < late_probability, rng.integers(1, max_delay + 1, steps), 0)
    disturbance = rng.normal(0.0, disturbance_std, steps)
    arriving = {}                 # sample index at which a command reaches the drive -> [(stamp k, u)]
    drive_torque, newest_applied_stamp = 0.0, -1
    applied_before = 0.0          # what the drive applied over the interval before the current sample
    errors, alpha, peak = [], np.array([np.nan] * 3), 0.0
    for k in range(steps):
        theta = plant.theta
        peak = max(peak, abs(theta))
        stamp = k * 1_000_000
        angle = float(encoder.measure(theta))
        applied = applied_before if torque_source == 'effort' else None
        estimates = rules.sample(stamp, angle, applied=applied)
        theta_hat, omega_hat = (estimates[-1].values[0], estimates[-1].values[1]) if estimates else (angle, 0.0)
        if estimates:
            alpha = np.array(estimates[-1].values[6:9])
        u = law.torque(float(reference.theta[k]), float(reference.omega[k]), float(reference.alpha[k]),
                       theta_hat, omega_hat, np.nan_to_num(alpha, nan=0.0)).torque
        # The estimator hears every command (it waits for it); the drive gets it `delay` samples late.
        rules.torque(stamp, u)
        arriving.setdefault(k + int(delays[k]), []).append((k, u))
        for command_stamp, command in arriving.pop(k, []):
            if command_stamp > newest_applied_stamp:          # a drive keeps the newest command
                drive_torque, newest_applied_stamp = command, command_stamp
        plant.advance(drive_torque + disturbance[k], dt)
        applied_before = drive_torque
        errors.append(theta - float(reference.theta[k]))
    truth = np.array(TRUE_ALPHA)
    return LateCommandResult(
        tracking_rms=float(np.sqrt(np.mean(np.square(errors)))),
        alpha_final=tuple(float(a) for a in alpha),
        alpha_error=float(np.max(np.abs(alpha - truth) / truth)),
        late_fraction=float(np.mean(delays > 0)),
        max_abs_angle=peak)
