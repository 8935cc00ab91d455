"""The drive's command rules (rukf_ros.dynamics.drive.CommandHold) with injected sample stamps: stale commands
are ignored, a command older than max_age gives zero torque until a recent one arrives, 0 disables it."""
import re

import pytest

from rukf_ros.dynamics.drive import CommandHold

MS = 1_000_000


def test_newest_command_is_applied_and_older_ones_are_ignored():
    hold = CommandHold(20 * MS, start_ns=0)
    assert hold.offer(5 * MS, 1.0)
    assert not hold.offer(3 * MS, -7.0)          # answers an older sample: stale
    assert hold.offer(5 * MS, 2.0)               # same sample: the later word wins
    assert hold.stale_commands == 1
    assert hold.apply(6 * MS) == (2.0, False)


def test_a_command_older_than_max_age_gives_zero_torque_until_a_recent_one():
    hold = CommandHold(20 * MS, start_ns=0)
    hold.offer(0, 1.5)
    applied = [hold.apply(k * MS)[0] for k in range(0, 26)]
    assert applied[:21] == [1.5] * 21            # ages 0..20 ms: within max_age
    assert applied[21:] == [0.0] * 5             # 21..25 ms: timed out
    assert hold.timed_out and hold.timeouts == 1 and hold.timed_out_samples == 5
    hold.offer(3 * MS, 9.0)                      # newer than the last, but still too old at 26 ms
    assert hold.apply(26 * MS) == (0.0, True)
    hold.offer(25 * MS, -0.5, sample_ns=26 * MS)  # recent: back to normal
    assert hold.apply(27 * MS) == (-0.5, False) and not hold.timed_out
    hold.offer(27 * MS, 0.25, sample_ns=27 * MS)
    assert [hold.apply(k * MS)[1] for k in (47, 48)] == [False, True]
    assert hold.timeouts == 2 and hold.timed_out_samples == 7


def test_before_any_command_the_age_counts_from_the_start():
    hold = CommandHold(2 * MS, start_ns=100 * MS)
    assert [hold.apply((100 + k) * MS) for k in range(4)] == [(0.0, False)] * 3 + [(0.0, True)]


def test_a_command_stamped_after_the_newest_sample_is_refused():
    hold = CommandHold(20 * MS, start_ns=0)
    hold.offer(10 * MS, 1.0, sample_ns=10 * MS)
    assert not hold.offer(2 ** 62, 5.0, sample_ns=11 * MS)        # a stray stamp far ahead
    assert hold.offer(31 * MS, 2.0, sample_ns=11 * MS)            # within max_age of the sample: taken
    assert hold.future_commands == 1 and hold.stale_commands == 0
    assert hold.offer(32 * MS, 3.0, sample_ns=12 * MS) and hold.apply(12 * MS) == (3.0, False)


def test_before_the_first_sample_a_command_stamped_past_the_start_is_refused():
    # A stray stamp (2038) before the drive's first sample must not become the newest command: every real
    # command would then be stale and the drive would never time out (the motor ran away on it).
    hold = CommandHold(3 * MS, start_ns=10 * MS)
    assert not hold.offer((2 ** 31 - 1) * 1_000_000_000, 5.0)                # no sample yet: against the start
    assert hold.future_commands == 1 and hold.stamp_ns is None
    assert hold.apply(10 * MS) == (0.0, False)
    assert hold.offer(10 * MS, 1.0, sample_ns=10 * MS) and hold.stale_commands == 0
    assert hold.apply(11 * MS) == (1.0, False)
    assert hold.offer(13 * MS, 0.5)                                           # within max_age of the start


def test_zero_turns_the_rules_off():
    hold = CommandHold(0)
    hold.offer(5, 0.7)
    assert hold.offer(2 ** 62, 0.2, sample_ns=0) and hold.offer(3, 0.7, sample_ns=0)   # the last received
    assert hold.apply(10 ** 12) == (0.7, False) and hold.timed_out_samples == 0
    assert hold.stale_commands == hold.future_commands == 0


@pytest.mark.parametrize('bad', [-1, 0.5, True, None])
def test_max_age_must_be_a_non_negative_integer(bad):
    with pytest.raises(ValueError, match='max_age_ns'):
        CommandHold(bad)


def test_a_timed_out_drive_brakes_on_its_velocity_and_lets_go_when_commands_return():
    hold = CommandHold(2 * MS, start_ns=0, brake_damping=0.5)
    hold.offer(0, 1.5)
    assert hold.apply(2 * MS, velocity=10.0) == (1.5, False)          # in time: the command, whatever the speed
    assert hold.apply(3 * MS, velocity=10.0) == (-5.0, True)          # timed out: -0.5 N m s/rad x 10 rad/s
    assert hold.apply(4 * MS, velocity=-2.0) == (1.0, True)
    assert hold.apply(5 * MS, velocity=float('nan')) == (0.0, True)   # no usable velocity: no brake torque
    hold.offer(5 * MS, -0.25, 5 * MS)
    assert hold.apply(5 * MS, velocity=10.0) == (-0.25, False)
    hold.configure(2 * MS, 0.0)                                        # no brake: zero torque when timed out
    assert hold.apply(8 * MS, velocity=10.0) == (0.0, True)


@pytest.mark.parametrize('damping, why', [(-1.0, 'must be >= 0 and <= 1000 (got -1.0)'),
                                          (float('inf'), 'must be finite (got inf)'),
                                          (True, 'expected a number, got True'),
                                          (2e3, 'must be >= 0 and <= 1000 (got 2000.0)')])   # motor_sim's range
def test_a_bad_brake_damping_is_refused_naming_the_parameter(damping, why):
    # CommandHold's brake_damping is motor_sim's timeout_brake_damping, declared beside it (dynamics.drive).
    with pytest.raises(ValueError, match=re.escape(f'timeout_brake_damping: {why}')):
        CommandHold(MS, brake_damping=damping)
    with pytest.raises(ValueError, match=re.escape(f'timeout_brake_damping: {why}')):
        CommandHold(MS).configure(MS, damping)
