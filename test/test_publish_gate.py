"""The estimator's publish gate (rukf_ros.motor_estimator.publish_gate) with injected times: estimates of
samples older than max_age on the node clock are not published once the stamps have been seen on the clock;
stamps on another clock never engage it; a reset disengages it; 0 disables it."""
import re

import pytest

from rukf_ros.motor_estimator.publish_gate import PublishGate

MS = 1_000_000


def _decisions(gate, events):
    return [gate.publish(stamp * MS, now * MS) for stamp, now in events]


def test_a_backlog_on_the_node_clock_is_not_published_and_a_fresh_sample_is():
    gate = PublishGate(0.02)
    # on the clock; then a backlog growing past 20 ms; then caught up
    events = [(1000, 1001), (1001, 1002), (1002, 1020), (1003, 1024), (1004, 1030), (1005, 1006)]
    assert _decisions(gate, events) == [True, True, True, False, False, True]
    assert gate.skipped == 2 and gate.on_clock


def test_stamps_on_another_clock_never_engage_it():
    gate = PublishGate(0.02)
    # a bag's stamps from 0 (or a test's) on a wall clock in 2026, and a sender slower than the clock
    events = [(k, 1_797_000_000_000 + 10 * k) for k in range(50)]
    assert all(_decisions(gate, events)) and gate.skipped == 0 and not gate.on_clock
    assert gate.publish(2 ** 62, 0)      # a stamp far ahead is published (not old)


def test_a_reset_disengages_it_until_the_stamps_are_on_the_clock_again():
    gate = PublishGate(0.02)
    assert _decisions(gate, [(1000, 1000), (1000, 2000)]) == [True, False]
    gate.reset()                                  # e.g. time jumped: a new timeline on another clock
    assert _decisions(gate, [(5, 2001), (6, 2002)]) == [True, True]
    assert _decisions(gate, [(2003, 2003), (2004, 2100)]) == [True, False]


def test_a_reset_while_behind_on_the_same_clock_keeps_it_engaged():
    # A flood put the node a second behind, then reset the filter (lost, outliers): the stamps go on from
    # where they were, on the same clock, a second old. They used to be published for as long as the node
    # stayed behind (~1.0 s old estimates for 20 s); they are as useless after the reset as before.
    gate = PublishGate(0.02)
    assert _decisions(gate, [(1000, 1000), (1001, 2001)]) == [True, False]
    gate.reset()
    assert _decisions(gate, [(1002, 2002), (1003, 2003)]) == [False, False]
    assert _decisions(gate, [(2004, 2005)]) == [True]          # caught up: published again
    assert gate.skipped == 3 and gate.on_clock


def test_zero_disables_it():
    gate = PublishGate(0.0)
    assert _decisions(gate, [(1000, 1000), (1000, 99_000)]) == [True, True] and gate.skipped == 0


@pytest.mark.parametrize('make', [lambda age: PublishGate(age), lambda age: PublishGate(0.02).configure(age)])
@pytest.mark.parametrize('age, why', [(-0.001, 'must be >= 0 and <= 3600 (got -0.001)'),
                                      (1e4, 'must be >= 0 and <= 3600 (got 10000.0)'),
                                      (float('nan'), 'must be finite (got nan)'),
                                      (float('inf'), 'must be finite (got inf)')])
def test_a_bad_age_is_refused_naming_max_publish_age(make, age, why):
    # The gate checks the range of its declaration, the estimator node's max_publish_age (not the controller's
    # max_estimate_age, whose rule it shares).
    with pytest.raises(ValueError, match=re.escape(f'max_publish_age: {why}')):
        make(age)
