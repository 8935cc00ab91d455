"""Loop delay: how late a torque command may be applied before the PD loop oscillates, and the age rules that
keep a live graph that falls behind inside that bound.

The truth for :func:`delay_margin` is a direct simulation of the delayed linear loop (rigid inertia, PD acting
on a delayed state), independent of the closed form. The drive's and the controller's defaults are then checked
on the plant with friction and saturation, driven by commands that arrive a fixed number of samples late: with
an age limit past the margin the loop oscillates into saturation (the contrast), with the defaults it never
acts on data that old and stays bounded."""
import math

import numpy as np
import pytest
from ros_helpers import declared_default

from rukf_ros.control.law import ControllerGains, FrictionCompensatingPD, delay_margin
from rukf_ros.control.reference import PaperReference
from rukf_ros.dynamics.drive import CommandHold
from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.nodes import controller, motor_sim

GAINS = ControllerGains()
J = 0.01
SAMPLE = 1e-3


def _delayed_pd_growth(kp, kd, inertia, delay, seconds=0.6, dt=2e-6):
    """|theta| of J theta'' = -kp theta(t - delay) - kd omega(t - delay) from theta(0) = 1e-3: the ratio of
    its envelope over the last and the first fifth of the run (> 1: growing, < 1: decaying)."""
    lag = int(round(delay / dt))
    steps = int(seconds / dt)
    theta = np.zeros(steps + 1)
    omega = np.zeros(steps + 1)
    theta[0] = 1e-3
    for k in range(steps):
        j = max(0, k - lag)
        u = -kp * theta[j] - kd * omega[j]
        omega[k + 1] = omega[k] + dt * u / inertia
        theta[k + 1] = theta[k] + dt * omega[k + 1]
    fifth = steps // 5
    return np.max(np.abs(theta[-fifth:])) / np.max(np.abs(theta[:fifth]))


@pytest.mark.parametrize('kp, kd', [(144.0, 1.68), (25.0, 0.7), (400.0, 2.0)])
def test_delay_margin_separates_decaying_from_growing_loops(kp, kd):
    margin = delay_margin(kp, kd, J)
    assert 0 < margin < 0.1
    assert _delayed_pd_growth(kp, kd, J, 0.8 * margin) < 1.0
    assert _delayed_pd_growth(kp, kd, J, 1.2 * margin) > 1.0


def test_delay_margin_of_the_default_gains_and_edge_cases():
    # kp = J wn^2, kd = 2 zeta J wn with wn = 120 rad/s, zeta = 0.7: crossover 185 rad/s, phase margin 65 deg.
    assert delay_margin(GAINS.kp, GAINS.kd, J) == pytest.approx(6.15e-3, rel=0.01)
    assert delay_margin(0.0, 0.0, J) == math.inf          # no feedback: nothing to destabilise
    assert delay_margin(144.0, 0.0, J) == 0.0             # undamped: no margin at all
    with pytest.raises(ValueError, match='J'):
        delay_margin(144.0, 1.68, 0.0)


@pytest.mark.parametrize('kp, kd, J_', [(144.0, 1.68, 1e-200), (144.0, 1.68, 5e-324), (1e6, 1e6, 1e-300),
                                        (1e6, 0.0, 1e-300), (1e6, 1e6, 1e3), (1e-300, 1e-300, 1e3)])
def test_delay_margin_is_a_number_for_any_accepted_inertia_and_gains(kp, kd, J_):
    # J 1e-200 used to end the controller in a ZeroDivisionError (J^2 underflows to 0).
    margin = delay_margin(kp, kd, J_)
    assert 0.0 <= margin < math.inf
    crossover = math.sqrt((kd * kd + math.hypot(kd * kd, 2.0 * J_ * kp)) / 2.0) / J_
    if math.isfinite(crossover) and crossover > 0:
        assert margin == pytest.approx(math.atan2(kd * crossover, kp) / crossover, rel=1e-12)
    if J_ == 1e-200:
        assert margin == pytest.approx(math.pi / 2 * J_ / kd, rel=1e-9)   # w_c = kd / J, phase margin 90 deg


def _late_loop(delay_samples, max_age_s, seconds=4.0, outage=None, brake_damping=0.0):
    """The plant (friction, saturation) under the PD + compensation law on its true state, each command
    reaching the drive ``delay_samples`` samples after the sample it answers; the drive applies it by
    CommandHold's rules, braking with ``brake_damping`` on its encoder velocity while timed out.
    ``outage(k)``: True for the samples whose command never arrives. Returns the largest tracking error (rad)."""
    truth = MotorParameters()
    plant = MotorPlant(truth, substep=1e-4)
    encoder = Encoder()
    law = FrictionCompensatingPD(GAINS, J=truth.J, omega_s=truth.omega_s)
    reference = PaperReference()
    hold = CommandHold(int(round(max_age_s * 1e9)), brake_damping=brake_damping)
    in_flight = []
    worst = 0.0
    angle = float(encoder.measure(0.0))
    for k in range(int(seconds / SAMPLE)):
        stamp = k * 1_000_000
        theta_r, omega_r, alpha_r = (float(v) for v in reference.evaluate(k * SAMPLE))
        theta, omega = float(plant.theta), float(plant.omega)
        previous, angle = angle, float(encoder.measure(theta))
        worst = max(worst, abs(theta - theta_r))
        if outage is None or not outage(k):
            in_flight.append((k + delay_samples, stamp,
                              law.torque(theta_r, omega_r, alpha_r, theta, omega, truth.alpha).torque))
        while in_flight and in_flight[0][0] <= k:
            _, command_stamp, torque = in_flight.pop(0)
            hold.offer(command_stamp, torque, stamp)
        applied, _ = hold.apply(stamp, velocity=(angle - previous) / SAMPLE)
        plant.advance(min(max(applied, -50.0), 50.0), SAMPLE)
    return worst


def test_default_age_limits_stay_inside_the_delay_margin():
    margin = delay_margin(GAINS.kp, GAINS.kd, J)
    for age in (declared_default(motor_sim.PARAMETERS, 'max_command_age'),
                declared_default(controller.PARAMETERS, 'max_estimate_age')):
        # The command of sample k is applied from sample k + 1 on at the earliest: one sample of delay always.
        assert 0 < age + SAMPLE < margin


def test_late_commands_beyond_the_margin_oscillate_unless_the_drive_refuses_them():
    default_age = declared_default(motor_sim.PARAMETERS, 'max_command_age')
    assert _late_loop(0, default_age) < 0.01
    # Commands late by less than the limit are used, and the loop tracks about as well as on time.
    assert _late_loop(2, default_age) < 0.01
    # Zero torque (every command refused) leaves the error at the reference's own size ...
    reference_size = float(np.max(np.abs(PaperReference().evaluate(np.arange(0.0, 4.0, SAMPLE))[0])))
    refused = _late_loop(20, default_age)
    assert refused <= reference_size + 0.01
    # ... while a 25 ms timeout lets commands 20 samples late through: the loop oscillates into saturation.
    assert _late_loop(20, 0.025) > 2.0 * refused


def _outages(k):
    """Commands lost for 150 of every 200 samples: a graph that is behind most of the time."""
    return k % 200 >= 50


def test_a_drive_that_brakes_on_timeout_stops_the_motor_instead_of_letting_it_coast():
    age = declared_default(motor_sim.PARAMETERS, 'max_command_age')
    damping = declared_default(motor_sim.PARAMETERS, 'timeout_brake_damping')
    seconds = 12.0
    reference_size = float(np.max(np.abs(PaperReference().evaluate(np.arange(0.0, seconds, SAMPLE))[0])))
    # Zero torque on timeout: each short stretch of control saturates towards the reference, then the motor
    # coasts on at tens of rad/s and friction alone stops it, far past the reference.
    coasting = _late_loop(0, age, seconds=seconds, outage=_outages)
    assert coasting > reference_size + 2.0
    # Braking on the drive's own encoder velocity while timed out (the quick stop of a drive that lost its
    # command stream): the motor stops within a few degrees, the error stays at the reference's size.
    braking = _late_loop(0, age, seconds=seconds, outage=_outages, brake_damping=damping)
    assert damping > 0 and braking < reference_size + 0.25
    # With the commands coming, the brake never engages and the loop tracks as before.
    assert _late_loop(2, age, brake_damping=damping) == _late_loop(2, age)
