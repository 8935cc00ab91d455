"""motor_sim in-process: lock-step and paced stepping, stamps, /clock, zero-order hold, bad commands,
discovery gate, parameters."""
import threading
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from ros_helpers import Probe, overrides, stamp_of
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.nodes import topics
from rukf_ros.nodes.joint_state import joint_state, stamp_ns
from rukf_ros.nodes.motor_sim import MotorSimNode
from rukf_ros.nodes.parameters import ParameterError
from rukf_ros.nodes.qos import CLOCK_QOS

DT = 1e-3


def _sim(context, **values):
    base = dict(real_time_factor=0.0, disturbance_std=0.0, command_timeout=5.0, settle_time=0.0)
    base.update(values)
    return MotorSimNode(context=context, parameter_overrides=overrides(**base))


def _answering_probe(context, sim, answer):
    """Probe that answers each encoder sample k with ``answer(k, stamp)`` (a message or None)."""
    probe = Probe(context, sim)
    command = probe.publisher(topics.TORQUE_COMMAND, JointState)
    encoder = []

    def on_encoder(msg):
        encoder.append(msg)
        reply = answer(len(encoder) - 1, msg.header.stamp)
        if reply is not None:
            command.publish(reply)

    probe.collect(topics.ENCODER, JointState, callback=on_encoder)
    truth = probe.collect(topics.TRUE_STATE, JointState)
    clock = probe.collect(topics.CLOCK, Clock, qos=CLOCK_QOS)
    return probe, command, encoder, truth, clock


def _run(probe, sim):
    """motor_sim's loop on the probe's executor (so the probe answers while it steps)."""
    sim.run(probe.executor, threading.Event())


def test_lock_step_applies_each_command_over_the_following_sample(ros_context):
    torques = [0.8 + 0.05 * k for k in range(20)]
    sim = _sim(ros_context, duration=0.02, wait_for_subscribers=['/motor/encoder:1'],
               wait_for_publishers=['/motor/torque_command:1'])
    probe, _, encoder, truth, clock = _answering_probe(
        ros_context, sim, lambda k, stamp: joint_state(stamp_ns(stamp), ['motor_joint'],
                                                       effort=[torques[k]]))
    try:
        _run(probe, sim)
        assert probe.spin_until(lambda: len(truth) == 20 and len(encoder) == 20)
        # Independent replay of the same torque sequence on the plant model, sample by sample.
        plant = MotorPlant(MotorParameters(J=0.01, alpha=(0.3, 0.2, 0.02), omega_s=2.4),
                           substep=1e-4)
        expected = []
        for u in torques:
            expected.append(plant.state.copy())
            plant.advance(u, DT)
        got = np.array([[m.position[0], m.velocity[0]] for m in truth])
        np.testing.assert_allclose(got, np.array(expected), rtol=0, atol=1e-12)
        assert [stamp_ns(m.header.stamp) for m in encoder] == [stamp_of(k * DT) for k in range(20)]
        assert [stamp_ns(m.header.stamp) for m in truth] == [stamp_of(k * DT) for k in range(20)]
        assert probe.spin_until(lambda: len(clock) == 20)
        assert [stamp_ns(c.clock) for c in clock] == [stamp_of(k * DT) for k in range(20)]
        resolution = 2 * np.pi / 4096
        for e, t in zip(encoder, truth):
            assert e.name == ['motor_joint'] and len(e.position) == 1
            assert abs(e.position[0] - t.position[0]) <= resolution / 2 + 1e-12
            counts = (e.position[0] + sim.grid_offset) / resolution
            assert abs(counts - round(counts)) < 1e-6          # a whole number of counts
        assert sim.late_commands == 0 and sim.done
        stats = sim.stats()
        assert stats['published'][topics.ENCODER] == 20
        assert stats['received'][topics.TORQUE_COMMAND] == 20
        assert stats['truth']['alpha'] == [0.3, 0.2, 0.02]
    finally:
        probe.close()


def test_a_light_rotor_is_integrated_or_refused_in_one_line(ros_context):
    # J 2e-6 under 1 N m reaches its 35 rad/s (it used to stay at 0, and J 5e-7 to overflow the node); with
    # the default max_torque 50 N m that inertia would need tens of thousands of substeps per sample: refused.
    with pytest.raises(ParameterError, match="'J'.*'max_torque'"):
        _sim(ros_context, J=2e-6)
    sim = _sim(ros_context, J=2e-6, max_torque=1.0, duration=0.05, wait_for_subscribers=['/motor/encoder:1'],
               wait_for_publishers=['/motor/torque_command:1'])
    probe, _, encoder, truth, _ = _answering_probe(
        ros_context, sim, lambda k, stamp: joint_state(stamp_ns(stamp), ['motor_joint'], effort=[1.0]))
    try:
        _run(probe, sim)
        assert probe.spin_until(lambda: len(truth) == 50)
        assert truth[-1].velocity[0] == pytest.approx(35.0, rel=1e-3)
        bad, = sim.set_parameters([Parameter('max_torque', value=50.0)])     # at runtime too
        assert not bad.successful and 'max_torque' in bad.reason
    finally:
        probe.close()


def test_clock_decimation_publishes_every_nth_sample_and_keeps_the_samples(ros_context):
    """clock_decimation 4: /clock carries the stamps of samples 0, 4, 8, ...; every sample still goes out,
    stamped as before, and the plant sees the same commands."""
    sim = _sim(ros_context, duration=0.02, clock_decimation=4, wait_for_subscribers=['/motor/encoder:1'],
               wait_for_publishers=['/motor/torque_command:1'])
    probe, _, encoder, truth, clock = _answering_probe(
        ros_context, sim, lambda k, stamp: joint_state(stamp_ns(stamp), ['motor_joint'], effort=[0.5]))
    try:
        _run(probe, sim)
        assert probe.spin_until(lambda: len(truth) == 20 and len(encoder) == 20 and len(clock) == 5)
        assert [stamp_ns(m.header.stamp) for m in encoder] == [stamp_of(k * DT) for k in range(20)]
        probe.spin_for(0.2)      # nothing more comes
        assert [stamp_ns(c.clock) for c in clock] == [stamp_of(k * DT) for k in range(0, 20, 4)]
        assert sim.stats()['published'][topics.CLOCK] == 5 and sim.late_commands == 0
    finally:
        probe.close()


def test_missing_and_bad_commands_hold_the_last_torque_and_are_counted(ros_context):
    def answer(k, stamp):
        s = stamp_ns(stamp)
        if k == 0:
            return joint_state(s, ['motor_joint'], effort=[0.9])
        if k == 1:
            return joint_state(s, ['motor_joint'], effort=[float('nan')])
        if k == 2:
            return joint_state(s, ['motor_joint'], effort=[])
        if k == 3:
            return joint_state(s, ['other_joint'], effort=[5.0])
        if k == 4:
            return joint_state(s, ['motor_joint', 'x'], effort=[5.0])
        if k == 6:
            return joint_state(s, ['motor_joint'], effort=[-1e300])   # clamped to max_torque
        return None  # k = 5: no answer at all

    # Five samples without a usable command: a drive timeout longer than that, so the last torque is held.
    sim = _sim(ros_context, duration=0.008, command_timeout=0.2, max_torque=2.0, max_command_age=0.02,
               wait_for_subscribers=['/motor/encoder:1'])
    probe, _, encoder, truth, _ = _answering_probe(ros_context, sim, answer)
    try:
        _run(probe, sim)
        assert probe.spin_until(lambda: len(truth) == 8)
        dropped = sim.counters.dropped
        assert dropped[f'{topics.TORQUE_COMMAND}:non_finite'] == 1
        assert dropped[f'{topics.TORQUE_COMMAND}:empty'] == 1
        assert dropped[f'{topics.TORQUE_COMMAND}:unknown_joint'] == 1
        assert dropped[f'{topics.TORQUE_COMMAND}:mismatched_arrays'] == 1
        assert sim.late_commands == 5      # samples 1..5 went on without their own command
        assert sim.clamped_commands == 1 and sim.torque == -2.0
        plant = MotorPlant(MotorParameters(), substep=1e-4)
        for _ in range(6):
            plant.advance(0.9, DT)         # held from sample 0
        np.testing.assert_allclose([truth[6].position[0], truth[6].velocity[0]], plant.state,
                                   atol=1e-12)
        plant.advance(-2.0, DT)            # sample 6's command, clamped
        np.testing.assert_allclose([truth[7].position[0], truth[7].velocity[0]], plant.state,
                                   atol=1e-12)
        assert all(np.isfinite(m.position[0]) for m in encoder)
    finally:
        probe.close()


def test_paced_mode_publishes_every_sample_with_regular_stamps(ros_context):
    sim = _sim(ros_context, duration=0.03, real_time_factor=2.0,
               wait_for_subscribers=['/motor/encoder:1'])
    probe, _, encoder, truth, _ = _answering_probe(
        ros_context, sim, lambda k, stamp: joint_state(stamp_ns(stamp), ['motor_joint'],
                                                       effort=[0.0]))
    try:
        _run(probe, sim)
        assert probe.spin_until(lambda: len(encoder) == 30)
        assert [stamp_ns(m.header.stamp) for m in encoder] == [stamp_of(k * DT) for k in range(30)]
        assert all(m.position[0] == 0.0 for m in truth)   # zero torque: the motor stays stuck
    finally:
        probe.close()


def test_paced_mode_reports_its_deadlines(ros_context):
    # Each paced sample waits for its deadline on the wall-time grid (rukf_ros.nodes.pacer); how late each went
    # out, however busy the machine, is counted and reported, and no sample goes out before its deadline.
    sim = _sim(ros_context, duration=0.03, real_time_factor=2.0, wait_for_subscribers=['/motor/encoder:1'])
    probe, _, encoder, _, _ = _answering_probe(
        ros_context, sim, lambda k, stamp: joint_state(stamp_ns(stamp), ['motor_joint'], effort=[0.0]))
    try:
        _run(probe, sim)
        assert probe.spin_until(lambda: len(encoder) == 30)
        pacing = sim.stats()['pacing']
        assert pacing['samples'] == 29 and 0 <= pacing['late'] <= 29 and 0 <= pacing['skipped'] <= pacing['late']
        assert pacing['late_fraction'] == pacing['late'] / 29
        assert 0.0 <= pacing['lateness']['p50'] <= pacing['lateness']['p99'] <= pacing['lateness']['max']
        assert sim.stats()['wall_time'] >= 29 * DT / 2.0
        _, _, values = sim._report()
        assert values['late_samples'] == pacing['late'] and values['skipped_deadlines'] == pacing['skipped']
    finally:
        probe.close()


def test_paced_drive_times_out_on_old_commands_and_applies_zero_torque(ros_context):
    # Each sample is answered, but by a command for a sample 30 ms earlier (a backed-up graph): a drive
    # with max_command_age 20 ms applies zero torque, and the encoder's effort says so.
    # (Paced at a quarter of real time, so that on a loaded machine the answers still come within their sample.)
    sim = _sim(ros_context, duration=0.03, real_time_factor=0.25, command_timeout=0.2, max_command_age=0.02,
               start_time=1.0,
               wait_for_subscribers=['/motor/encoder:1'])
    probe, _, encoder, truth, _ = _answering_probe(
        ros_context, sim, lambda k, stamp: joint_state(stamp_ns(stamp) - stamp_of(0.03), ['motor_joint'],
                                                       effort=[1.0]))
    try:
        _run(probe, sim)
        assert probe.spin_until(lambda: len(encoder) == 30)
        assert [m.effort[0] for m in encoder] == [0.0] * 30
        assert all(m.position[0] == 0.0 for m in truth)   # 1 N m would break the 0.3 N m static friction
        # Samples applied before the first (old) command arrived are not timed out (their age counts from the
        # start, under 20 ms): on a loaded machine the first answers may come a few samples late.
        assert 20 <= sim.hold.timed_out_samples <= 29 and sim.hold.timeouts == 1
    finally:
        probe.close()


def test_a_timed_out_drive_brakes_a_moving_motor_to_rest(ros_context):
    # Spinning at 20 rad/s and never commanded: friction alone would take about 0.3 s to stop it; the drive's
    # brake (timeout_brake_damping on its encoder velocity) stops it within the 60 ms, and its effort says so.
    sim = _sim(ros_context, duration=0.06, command_timeout=0.005, initial_omega=20.0, disturbance_std=0.0,
               wait_for_subscribers=['/motor/encoder:1'])
    probe, _, encoder, truth, _ = _answering_probe(ros_context, sim, lambda k, stamp: None)
    try:
        _run(probe, sim)
        assert probe.spin_until(lambda: len(truth) == 60)
        efforts = [m.effort[0] for m in encoder]
        assert efforts[0] == 0.0 and all(e <= 0.0 for e in efforts) and min(efforts) < -10.0
        assert abs(truth[-1].velocity[0]) < 0.5 and sim.hold.timed_out_samples > 50
    finally:
        probe.close()


def test_paced_drive_ignores_a_command_older_than_the_newest(ros_context):
    # Sample k is answered (+0.5 N m), then a command for sample k-1 arrives (-0.5 N m): stale, ignored.
    # The drive's timeout is 1 s of samples: on a starved machine the answers may come many samples late, and
    # the brake must not engage (timed_out_samples) for a reason this test is not about.
    sim = _sim(ros_context, duration=0.02, real_time_factor=0.5, command_timeout=0.2, max_command_age=1.0,
               wait_for_subscribers=['/motor/encoder:1'])
    probe = Probe(ros_context, sim)
    command = probe.publisher(topics.TORQUE_COMMAND, JointState)
    encoder = []

    def on_encoder(msg):
        encoder.append(msg)
        stamp = stamp_ns(msg.header.stamp)
        command.publish(joint_state(stamp, ['motor_joint'], effort=[0.5]))
        if len(encoder) > 1:
            command.publish(joint_state(stamp - stamp_of(DT), ['motor_joint'], effort=[-0.5]))

    probe.collect(topics.ENCODER, JointState, callback=on_encoder)
    try:
        _run(probe, sim)
        assert probe.spin_until(lambda: len(encoder) == 20 and sim.hold.stale_commands == 19)
        assert -0.5 not in [m.effort[0] for m in encoder]
        assert sim.torque == 0.5 and sim.hold.timed_out_samples == 0
    finally:
        probe.close()


def test_start_is_gated_on_the_graph(ros_context):
    sim = _sim(ros_context, duration=0.01, startup_timeout=0.3,
               wait_for_subscribers=['/motor/encoder:1', '/nobody/listens:1'])
    probe, _, encoder, _, _ = _answering_probe(ros_context, sim, lambda k, s: None)
    try:
        _run(probe, sim)
        assert sim.exit_code == 1 and sim.sample == -1
        probe.spin_for(0.1)
        assert encoder == []
    finally:
        probe.close()


def test_parameters_at_start_and_at_runtime(ros_context):
    with pytest.raises(ParameterError, match='substep'):
        _sim(ros_context, substep=0.01)                   # longer than the 1 ms sample period
    with pytest.raises(ParameterError, match='wait_for_subscribers'):
        _sim(ros_context, wait_for_subscribers=['encoder'])
    sim = _sim(ros_context)
    try:
        ok, = sim.set_parameters([Parameter('real_time_factor', value=2.0)])
        assert ok.successful and sim.params['real_time_factor'] == 2.0
        assert sim.pacing_changed.is_set()
        bad, = sim.set_parameters([Parameter('real_time_factor', value=5000.0)])
        assert not bad.successful and 'real_time_factor' in bad.reason
        bad, = sim.set_parameters([Parameter('sample_rate', value=500.0)])
        assert not bad.successful and 'sample_rate' in bad.reason
    finally:
        sim.destroy_node()


def test_paced_latency_counts_late_commands_too(ros_context):
    # Every sample is answered only by a command for the sample two before it (a graph two samples behind).
    # Timing only the command of the newest sample counted none of these (count 0, no figure at all); each
    # is timed from its own sample's publication, so at least from the probe taking sample k-2 to it taking
    # sample k (when it answers k-2): 2 periods of the pacing on a quiet machine, checked per command. (A
    # starved machine may publish samples in a burst, so 2 periods as such are not assured.)
    sim = _sim(ros_context, duration=0.03, real_time_factor=1.0, command_timeout=0.2,
               wait_for_subscribers=['/motor/encoder:1'])
    taken = []      # wall time at which the probe took each sample

    def answer(k, stamp):
        taken.append(time.monotonic())
        return joint_state(stamp_ns(stamp) - stamp_of(2 * DT), ['motor_joint'], effort=[0.0]) if k >= 2 else None

    probe, _, encoder, _, _ = _answering_probe(ros_context, sim, answer)
    try:
        _run(probe, sim)
        assert probe.spin_until(lambda: len(encoder) == 30 and len(sim.command_latencies) == 28)
        latency = sim.command_latency()
        assert latency and latency['count'] == 28         # samples 0..27, each answered once, two samples on
        # Command j left the probe when it took sample j + 2, and sample j was published before the probe took it.
        lower_bounds = np.asarray(taken[2:]) - np.asarray(taken[:-2])
        assert np.all(np.asarray(sim.command_latencies) >= lower_bounds)
    finally:
        probe.close()


def test_waiting_for_the_graph_is_said_once_with_what_is_missing(ros_context):
    """Before its first sample motor_sim waits for wait_for_subscribers; it says so once, naming what it
    waits for (it logged nothing, so a waiting motor_sim looked hung)."""
    from node_driver import Warnings
    from rclpy.executors import SingleThreadedExecutor
    sim = _sim(ros_context, duration=0.01, wait_for_subscribers=['/motor/encoder:1'], startup_timeout=0.3)
    infos = []
    log = Warnings(sim)
    log.info = lambda text, **kwargs: infos.append(text)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(sim)
    try:
        assert sim._wait_for_graph(executor, threading.Event()) is False     # nobody subscribes: times out
        waiting = [line for line in infos if line.startswith('waiting')]
        assert waiting == ['waiting (at most startup_timeout 0.3 s) before the first sample: '
                           '/motor/encoder has 0/1 subscribers'], infos
        assert len(log.lines) == 1 and 'graph incomplete' in log.lines[0]
    finally:
        executor.shutdown(timeout_sec=1.0)
        sim.destroy_node()


@pytest.mark.parametrize('publish_clock', [True, False])
def test_the_grid_skips_ahead_only_when_stamps_are_simulated_time(ros_context, publish_clock):
    # Wall-clock stamps that fell behind the wall clock would make every estimate too old for the graph.
    sim = _sim(ros_context, publish_clock=publish_clock)
    try:
        assert sim.pacer.skip_ahead is publish_clock
    finally:
        sim.destroy_node()


def test_wall_stamps_and_the_deadline_grid_share_their_origin(ros_context):
    # The live graph's stamps are start + k / rate on the wall clock, its deadlines on the monotonic clock. The
    # grid's origin was taken after the first sample was published: a slow first publish (a fresh process's DDS
    # set-up, 4-5 ms in the fused loop) then put every later sample that much behind its stamp, so that every
    # estimate reached the controller older than max_estimate_age (3 ms) and was answered with zero torque.
    sim = _sim(ros_context, duration=0.3, real_time_factor=1.0, publish_clock=False)
    probe = Probe(ros_context, sim)
    behind_ms = []
    publish = sim._publish_sample

    def slow_first_publish(k, stamp, applied=0.0):
        publish(k, stamp, applied)
        if k == 0:
            time.sleep(0.1)
        behind_ms.append((time.time_ns() - stamp) * 1e-6)

    sim._publish_sample = slow_first_publish
    try:
        _run(probe, sim)
        assert len(behind_ms) == 300
        # Late after the stall, the loop catches up (wall stamps never skip ahead): the last third is on its stamps.
        assert np.median(behind_ms[200:]) < 50.0, np.median(behind_ms[200:])
    finally:
        probe.close()
        sim.destroy_node()
