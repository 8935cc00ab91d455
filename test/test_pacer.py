"""The paced loop's deadline grid (rukf_ros.nodes.pacer) on a fake clock: deterministic, whatever the machine."""
import pytest

from rukf_ros.nodes.pacer import Pacer

PERIOD = 1_000_000       # ns: 1 kHz
OVERSHOOT = 140_000      # what an executor wait overshoots its timeout by, as measured here


class FakeLoop:
    """A clock, a sleep that is exact, and an executor whose waits overshoot; a command arrives
    ``answer_after`` ns after each sample is published (None: never)."""

    def __init__(self, answer_after=300_000):
        self.now = 5_000_000_000
        self.answer_after = answer_after
        self.published = self.now
        self.serve_calls = []

    def now_ns(self):
        return self.now

    def sleep_ns(self, duration):
        assert duration >= 0
        self.now += duration

    def answered(self):
        return self.answer_after is not None and self.now >= self.published + self.answer_after

    def serve(self, timeout_s):
        timeout = int(round(timeout_s * 1e9))
        self.serve_calls.append((self.now, timeout))
        arrival = self.published + self.answer_after if self.answer_after is not None else None
        if arrival is not None and self.now < arrival <= self.now + timeout:
            self.now = arrival + 20_000            # the callback runs
        else:
            self.now += timeout + OVERSHOOT if timeout > 0 else 5_000

    def publish(self):
        self.published = self.now


def _pacer(loop, **kw):
    return Pacer(PERIOD, now_ns=loop.now_ns, sleep_ns=loop.sleep_ns, **kw)


def test_deadlines_are_met_exactly_although_executor_waits_overshoot():
    loop = FakeLoop()
    pacer = _pacer(loop)
    origin = loop.now
    pacer.start()
    for k in range(1, 1001):
        lateness = pacer.wait(loop.serve, loop.answered)
        assert lateness == 0 and loop.now == origin + k * PERIOD
        loop.publish()
    # No executor wait was asked to run past the wake-up point before its deadline.
    for at, timeout in loop.serve_calls:
        k = (at - origin) // PERIOD + 1
        assert timeout == 0 or at + timeout <= origin + k * PERIOD - pacer.margin_ns
    report = pacer.report()
    assert report['samples'] == 1000 and report['late'] == 0 and report['skipped'] == 0
    assert report['lateness'] == {'p50': 0.0, 'p99': 0.0, 'max': 0.0}


def test_a_command_never_answered_is_waited_for_until_the_deadline_not_past_it():
    loop = FakeLoop(answer_after=None)
    pacer = _pacer(loop)
    origin = loop.now
    pacer.start()
    for k in range(1, 101):
        pacer.wait(loop.serve, loop.answered)
        # The last executor polls may overshoot the deadline by one poll (5 us here), never by a wait's overshoot.
        assert origin + k * PERIOD <= loop.now <= origin + k * PERIOD + 5_000
        loop.publish()
    assert pacer.report()['late'] == 0


def test_a_sample_late_by_less_than_a_period_keeps_the_grid():
    loop = FakeLoop()
    pacer = _pacer(loop)
    origin = loop.now
    pacer.start()
    for _ in range(3):
        pacer.wait(loop.serve, loop.answered)
        loop.publish()
    loop.now += 1_400_000                  # the loop's own work took 1.4 periods once
    assert pacer.wait(loop.serve, loop.answered) == 400_000
    loop.publish()
    assert pacer.wait(loop.serve, loop.answered) == 0    # caught up: the fifth deadline is where it was
    assert loop.now == origin + 5 * PERIOD
    report = pacer.report()
    assert report['late'] == 1 and report['skipped'] == 0 and report['late_fraction'] == pytest.approx(1 / 5)
    assert report['lateness']['max'] == pytest.approx(400e-6)


def test_a_sample_late_by_more_than_a_period_is_counted_and_the_grid_skips_ahead():
    loop = FakeLoop()
    pacer = _pacer(loop)
    origin = loop.now
    pacer.start()
    pacer.wait(loop.serve, loop.answered)
    loop.publish()
    loop.now += 3_500_000                  # a stall of 3.5 periods
    assert pacer.wait(loop.serve, loop.answered) == 2_500_000
    loop.publish()
    # No burst of catch-up samples: the next deadline is the grid's next one after the stall.
    pacer.wait(loop.serve, loop.answered)
    assert loop.now == origin + 5 * PERIOD
    report = pacer.report()
    assert report['skipped'] == 1 and report['late'] == 1 and report['samples'] == 3


def test_a_new_period_starts_a_new_grid_from_now():
    loop = FakeLoop()
    pacer = _pacer(loop)
    pacer.start()
    pacer.wait(loop.serve, loop.answered)
    loop.now += 123
    restart = loop.now
    pacer.start(PERIOD * 2)               # real_time_factor halved
    pacer.wait(loop.serve, loop.answered)
    assert loop.now == restart + 2 * PERIOD and pacer.report()['late'] == 0


def test_a_stop_ends_the_wait_at_once():
    loop = FakeLoop(answer_after=None)
    pacer = _pacer(loop)
    pacer.start()
    start = loop.now
    assert pacer.wait(loop.serve, loop.answered, stop=lambda: True) == 0
    assert loop.now == start


def test_without_skip_ahead_a_stalled_loop_catches_up_on_the_grid():
    # Samples stamped with the wall clock: their grid must stay on it, so the loop bursts to catch up.
    loop = FakeLoop()
    pacer = _pacer(loop, skip_ahead=False)
    origin = loop.now
    pacer.start()
    pacer.wait(loop.serve, loop.answered)
    loop.publish()
    loop.now += 3_500_000
    assert pacer.wait(loop.serve, loop.answered) == 2_500_000
    assert pacer.wait(loop.serve, loop.answered) == 1_500_000     # at once: the third deadline is past too
    assert pacer.wait(loop.serve, loop.answered) == 500_000
    assert pacer.wait(loop.serve, loop.answered) == 0 and loop.now == origin + 5 * PERIOD
    report = pacer.report()
    assert report['skipped'] == 2 and report['late'] == 3


def test_a_grid_started_from_an_earlier_instant_keeps_its_deadlines_on_it():
    # motor_sim's stamps count from the instant it read its clock; a first publish that took 4 ms must not move
    # every deadline 4 ms off its stamp (the loop is late once, then on the grid of the stamps).
    loop = FakeLoop()
    origin = loop.now
    loop.now += 4 * PERIOD                       # the slow first sample
    pacer = _pacer(loop, skip_ahead=False)
    pacer.start(PERIOD, origin_ns=origin)
    for k in range(1, 11):
        loop.publish()
        pacer.wait(loop.serve, loop.answered)
        assert pacer.deadline_ns == origin + (k + 1) * PERIOD
    assert loop.now == origin + 10 * PERIOD      # caught up: on the deadline of the stamps' grid


def test_with_serve_late_a_late_sample_still_takes_what_is_ready_before_the_next():
    # The fused loop (serve_late) hands a sample's estimate and command over in the process: one serve answers
    # it. Late (a stall of the process), the wait used to return without serving, so the loop published sample
    # after sample before any command came back: the drive timed the commands out and braked through the catch-up.
    class HandOver(FakeLoop):
        def answered(self):
            return self.published <= self.handed

        def serve(self, timeout_s):
            super().serve(timeout_s)
            self.handed = self.published

    loop = HandOver()
    loop.handed = loop.now
    pacer = _pacer(loop, skip_ahead=False, serve_late=True)
    pacer.start()
    pacer.wait(loop.serve, loop.answered)
    loop.publish()
    loop.now += 3_500_000                    # a stall, then the chain of the sample published before it
    for _ in range(3):
        calls = len(loop.serve_calls)
        assert pacer.wait(loop.serve, loop.answered) > PERIOD // 10
        assert len(loop.serve_calls) == calls + 1 and loop.answered()
        loop.publish()
