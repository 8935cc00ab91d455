"""The controller's input rules, table by table: stamps admitted or dropped, watchdog stages on the
receiving clock with hysteresis, plausible ranges, throttled logging."""
import math
import re

import pytest

from rukf_ros.control.supervisor import (
    EstimateAge,
    Plausibility,
    StampTimeline,
    ThrottledLog,
    Watchdog,
    WatchdogTimeouts,
)

MS = 1_000_000
S = 1000 * MS
U, D, R, J = 'use', 'duplicate_stamp', 'out_of_order', 'stamp_jump'
FAR = 2_147_000_000_000          # ms: a stamp in 2038

# (name, confirmations, [(stamp ms, arrival ms)], [verdict], {index: reference time s}, restarts)
TIMELINE_CASES = [
    ('steady stream', 3, [(1000, 0), (1001, 1), (1002, 2)], [U, U, U], {0: 0.0, 2: 0.002}, 0),
    ('duplicate', 3, [(1000, 0), (1000, 1)], [U, D], {}, 0),
    ('small step back', 3, [(1000, 0), (1001, 1), (950, 2), (1002, 3)], [U, U, R, U], {3: 0.002}, 0),
    ('step back = threshold', 3, [(1000, 0), (900, 1)], [U, R], {}, 0),
    ('bag restarted, confirmed', 3, [(1000, 0), (1001, 1), (0, 2), (1, 3), (2, 4), (3, 5)],
     [U, U, J, J, U, U], {4: 0.0, 5: 0.001}, 1),
    ('one stray stamp in 2038', 3, [(1000, 0), (FAR, 1), (1001, 2)], [U, J, U], {2: 0.001}, 0),
    ('stamp 0 once', 3, [(1000, 0), (0, 1), (1001, 2)], [U, J, U], {2: 0.001}, 0),
    ('gap the clock made too', 3, [(1000, 0), (6000, 5000), (6001, 5001)], [U, U, U], {2: 5.001}, 0),
    ('forward jump the clock did not make', 3, [(1000, 0), (6000, 1), (1001, 2)], [U, J, U], {}, 0),
    ('clock stalled, stamps steady', 3, [(1000, 0), (1001, 2000)], [U, U], {1: 0.001}, 0),
    ('adopt at once', 1, [(1000, 0), (0, 1), (1, 2)], [U, U, U], {1: 0.0, 2: 0.001}, 1),
    ('a jump broken by another jump starts counting again', 3,
     [(1000, 0), (0, 1), (1, 2), (900000, 3), (2, 4), (3, 5), (4, 6)], [U, J, J, J, J, J, U], {6: 0.0}, 1),
    ('two estimators interleaved: the established one wins', 3,
     [(1000 + k // 2, k) if k % 2 == 0 else (500000 + k // 2, k) for k in range(20)],
     [U if k % 2 == 0 else J for k in range(20)], {18: 0.009}, 0),
]


@pytest.mark.parametrize('name, confirmations, events, verdicts, references, restarts', TIMELINE_CASES,
                         ids=[case[0] for case in TIMELINE_CASES])
def test_stamp_timeline(name, confirmations, events, verdicts, references, restarts):
    timeline = StampTimeline(0.1, confirmations)
    got = [timeline.admit(stamp * MS, arrival * MS) for stamp, arrival in events]
    assert [a.verdict for a in got] == verdicts
    for index, t in references.items():
        assert got[index].reference_s == pytest.approx(t, abs=1e-12)
    assert timeline.restarts == restarts == sum(a.restarted for a in got)


N, C, Z = 'normal', 'no_compensation', 'zero_torque'

# (name, recovery_time s, [('e' estimate | 'c' check, node clock ms)], [stage after each], engaged)
WATCHDOG_CASES = [
    ('fresh stream', 0.1, [('e', 0), ('c', 10), ('e', 10), ('c', 50), ('e', 50)], [N] * 5, (0, 0)),
    ('stale, then zero, then back in stages', 0.1,
     [('e', 0), ('c', 50), ('c', 51), ('c', 200), ('c', 201), ('e', 250), ('e', 290), ('e', 340),
      ('e', 350), ('e', 360)],
     [N, N, C, C, Z, C, C, C, N, N], (2, 1)),
    ('a gap seen only when the next estimate comes', 0.1,
     [('e', 0), ('e', 300), ('e', 340), ('e', 380), ('e', 399), ('e', 400)], [N, C, C, C, C, N], (1, 1)),
    ('a gap during recovery starts it again', 0.1,
     [('e', 0), ('c', 60), ('e', 60), ('e', 100), ('e', 151), ('e', 200), ('e', 250), ('e', 251)],
     [N, C, C, C, C, C, C, N], (1, 0)),
    ('estimates just slower than stale_timeout hold no_compensation', 0.1,
     [('e', 0)] + [item for k in range(1, 20) for item in (('c', 60 * k - 1), ('e', 60 * k))],
     [N] + [C] * 38, (1, 0)),
    ('no hysteresis', 0.0, [('e', 0), ('c', 300), ('e', 300)], [N, Z, N], (1, 1)),
    ('checks never recover', 0.1, [('e', 0), ('c', 60), ('e', 100), ('c', 300)], [N, C, C, C], (1, 0)),
    ('node clock went back: age counts from the jump', 0.1,
     [('e', 1000), ('c', 900), ('c', 950), ('c', 951)], [N, N, N, C], (1, 0)),
    ('no estimate yet', 0.1, [('c', 0), ('c', 10_000)], [N, N], (0, 0)),
]


@pytest.mark.parametrize('name, recovery, events, stages, engaged', WATCHDOG_CASES,
                         ids=[case[0] for case in WATCHDOG_CASES])
def test_watchdog(name, recovery, events, stages, engaged):
    watchdog = Watchdog(WatchdogTimeouts(0.05, 0.2, recovery))
    got, moves = [], []
    for kind, ms in events:
        moves += (watchdog.on_estimate if kind == 'e' else watchdog.check)(ms * MS)
        got.append(watchdog.stage)
    assert got == stages
    assert (watchdog.engaged[C], watchdog.engaged[Z]) == engaged
    # The transitions returned chain up from normal to the final stage, each a real change.
    stage = N
    for old, new in moves:
        assert old == stage and new != old
        stage = new
    assert stage == watchdog.stage


def test_watchdog_age_is_on_the_receiving_clock_only():
    watchdog = Watchdog(WatchdogTimeouts(0.05, 0.2, 0.1))
    assert watchdog.age(123) == math.inf and watchdog.check(10**18) == [] and watchdog.stage == N
    watchdog.on_estimate(5 * S)
    assert watchdog.age(5 * S + 30 * MS) == pytest.approx(0.03)
    assert watchdog.stale(5 * S + 51 * MS) and not watchdog.stale(5 * S + 50 * MS)


@pytest.mark.parametrize('max_age, stamp_ms, now_ms, stale', [
    (0.05, 1000, 1050, False),     # exactly max_age: still fresh
    (0.05, 1000, 1051, True),
    (0.05, 1000, 2000, True),      # a second old (a backed-up queue)
    (0.05, 1010, 1000, False),     # stamped a little ahead of the receiving clock
    (0.0, 0, 10 ** 9, False),      # disabled
])
def test_estimate_age_by_stamp_on_the_receiving_clock(max_age, stamp_ms, now_ms, stale):
    rule = EstimateAge(max_age)
    assert rule.stale(stamp_ms * MS, now_ms * MS) is stale
    assert rule.age(stamp_ms * MS, now_ms * MS) == pytest.approx((now_ms - stamp_ms) / 1000)


def test_a_stale_estimate_gives_zero_torque_and_recovery_starts_from_the_next_fresh_one():
    watchdog = Watchdog(WatchdogTimeouts(0.05, 0.2, 0.1))
    for ms in range(0, 30, 10):
        watchdog.on_estimate(ms * MS)
    assert watchdog.stage == N
    assert watchdog.on_stale_estimate(30 * MS) == [(N, Z)]
    assert watchdog.stage == Z and watchdog.stale_estimates == 1 and watchdog.engaged[Z] == 1
    assert watchdog.age(30 * MS) == pytest.approx(0.01)      # not an arrival: the last fresh one was at 20 ms
    watchdog.on_stale_estimate(31 * MS)
    assert watchdog.stage == Z and watchdog.engaged[Z] == 1  # entered once
    stages = []
    for ms in range(40, 200, 10):                           # fresh again: one stage at a time, with hysteresis
        watchdog.on_estimate(ms * MS)
        stages.append(watchdog.stage)
    assert stages[:10] == [C] * 10 and stages[10:] == [N] * 6    # normal once fresh for 0.1 s (from 40 ms)
    assert watchdog.engaged == {C: 1, Z: 1}


def test_a_fresh_estimate_after_a_backlog_continues_the_timeline():
    rule = EstimateAge(0.05)
    # Used at 1000 ms; then a backlog: estimates a second old (stamp steps of 1 ms, clock steps of 1 ms);
    # then the first fresh one: the stamp steps 1 s forward, the clock 1 ms.
    events = [(1000, 1000)] + [(1000 + k, 2000 + k) for k in range(1, 4)] + [(2003, 2004), (2004, 2005)]
    for vouch, verdicts, references in ((True, [U] * 6, [0.0, 0.001, 0.002, 0.003, 1.003, 1.004]),
                                        (False, [U] * 4 + [J, J], [0.0, 0.001, 0.002, 0.003])):
        timeline = StampTimeline(0.1, 3)
        got = [timeline.admit(s * MS, a * MS, on_clock=vouch and rule.on_clock(s * MS, a * MS)) for s, a in events]
        assert [g.verdict for g in got] == verdicts
        assert [g.reference_s for g in got if g.used] == pytest.approx(references)
        assert timeline.restarts == 0


@pytest.mark.parametrize('stray', [0, FAR], ids=['stamp 0', '2038'])
def test_a_stray_first_estimate_does_not_set_the_origin_of_the_estimates_on_the_clock(stray):
    # The first estimate is a stray (0 or 2038) arriving at 10 s; the real ones are on the clock. They must
    # start the reference at 0, not run it from the stray's stamp (it used to start at 10 s: the first real
    # commands saturated), and none of them is dropped.
    rule = EstimateAge(0.003)
    events = [(stray, 10000)] + [(10000 + k, 10000 + k) for k in range(1, 5)]
    timeline = StampTimeline(0.1, 3)
    got = [timeline.admit(s * MS, a * MS, on_clock=rule.on_clock(s * MS, a * MS)) for s, a in events]
    assert [g.verdict for g in got] == [U] * 5
    assert [g.reference_s for g in got[1:]] == pytest.approx([0.0, 0.001, 0.002, 0.003])
    assert got[1].restarted and timeline.restarts == 1
    # Once the origin is on the clock, a stray is dropped as before.
    assert timeline.admit(stray * MS, 10005 * MS, on_clock=False).verdict == J


def test_on_clock_needs_the_stamp_near_the_clock_either_way():
    rule = EstimateAge(0.05)
    assert rule.on_clock(1000 * MS, 1050 * MS) and rule.on_clock(1050 * MS, 1000 * MS)
    assert not rule.on_clock(1000 * MS, 1051 * MS) and not rule.on_clock(FAR * MS, 1000 * MS)
    assert not EstimateAge(0.0).on_clock(1000 * MS, 1000 * MS)


def test_stale_estimates_alone_let_the_arrival_watchdog_run_on():
    watchdog = Watchdog(WatchdogTimeouts(0.05, 0.2, 0.1))
    watchdog.on_estimate(0)
    for ms in range(1, 300):
        watchdog.on_stale_estimate(ms * MS)
    assert watchdog.stage == Z and watchdog.stale(299 * MS) and watchdog.check(299 * MS) == []


@pytest.mark.parametrize('theta, omega, implausible', [
    (0.0, 0.0, False), (1e4, -1e3, False), (-1e4, 1e3, False), (1.0001e4, 0.0, True),
    (0.0, -1000.5, True), (1e308, 0.0, True), (0.0, float('nan'), True), (float('inf'), 0.0, True),
])
def test_plausible_state(theta, omega, implausible):
    rules = Plausibility(1e4, 1e3, (-1.0, -1.0, -0.1), (10.0, 10.0, 1.0))
    reason = rules.state(theta, omega)
    assert (reason is not None) == implausible
    if implausible:
        assert 'outside' in reason


@pytest.mark.parametrize('alpha, bad_index', [
    ((0.3, 0.2, 0.02), None), ((-1.0, -1.0, -0.1), None), ((10.0, 10.0, 1.0), None),
    ((1e308, 0.2, 0.02), 0), ((-1e308, 0.2, 0.02), 0), ((0.3, 10.5, 0.02), 1), ((0.3, 0.2, -0.2), 2),
    ((0.3, float('nan'), 0.02), 1),
])
def test_plausible_friction(alpha, bad_index):
    rules = Plausibility(1e4, 1e3, (-1.0, -1.0, -0.1), (10.0, 10.0, 1.0))
    reason = rules.friction(alpha)
    assert reason is None if bad_index is None else reason.startswith(f'alpha{bad_index} = ')


def test_throttled_log():
    log = ThrottledLog(1.0)
    lines = [log.note(f'event {k}', t) for k, t in enumerate((0.0, 0.1, 0.5, 1.2, 1.3, 5.0))]
    assert lines[0] == 'event 0' and lines[1] is None and lines[2] is None and lines[4] is None
    assert lines[3] == 'event 3 (2 similar held back in the last 1.2 s)'
    assert lines[5] == 'event 5 (1 similar held back in the last 3.8 s)'
    assert log.held_back == 3
    unthrottled = ThrottledLog(0.0)
    assert all(unthrottled.note('x', 0.0) == 'x' for _ in range(3))


@pytest.mark.parametrize('make, word', [
    (lambda: WatchdogTimeouts(0.2, 0.1), 'zero_torque_timeout: must be >= stale_timeout 0.2 (got 0.1)'),
    (lambda: WatchdogTimeouts(0.0, 0.1), 'stale_timeout: must be > 0 and <= 3600 (got 0.0)'),
    (lambda: WatchdogTimeouts(0.05, 0.1, -1.0), 'recovery_time: must be >= 0 and <= 3600 (got -1.0)'),
    (lambda: WatchdogTimeouts(0.05, 1e4), 'zero_torque_timeout: must be > 0 and <= 3600'),   # the node's range
    (lambda: WatchdogTimeouts(0.05, 0.2, 1e5), 'recovery_time: must be >= 0 and <= 3600'),
    (lambda: WatchdogTimeouts(0.05, 0.2, '0'), "recovery_time: expected a number, got '0'"),
    (lambda: EstimateAge(-0.1), 'max_estimate_age: must be >= 0 and <= 3600 (got -0.1)'),
    (lambda: EstimateAge(math.nan), 'max_estimate_age: must be finite (got nan)'),
    (lambda: EstimateAge(1e4), 'max_estimate_age: must be >= 0 and <= 3600 (got 10000.0)'),    # the node's range
    (lambda: StampTimeline(0.1, 0), 'jump_confirmations: must be >= 1 and <= 1000 (got 0)'),
    (lambda: StampTimeline(0.1, 1001), 'jump_confirmations: must be >= 1 and <= 1000 (got 1001)'),
    (lambda: StampTimeline(0.1, 2.5), 'jump_confirmations: expected an integer, got 2.5'),
    (lambda: StampTimeline(float('nan')), 'time_jump_threshold: must be finite (got nan)'),
    (lambda: StampTimeline(0.0), 'time_jump_threshold: must be > 0 and <= 1e+06 (got 0.0)'),
    (lambda: StampTimeline(2e6), 'time_jump_threshold: must be > 0 and <= 1e+06 (got 2000000.0)'),
    (lambda: StampTimeline(0.1).configure(0.1, 0), 'jump_confirmations: must be >= 1'),
    (lambda: Plausibility(1.0, 1.0, (0.0, 0.0), (1.0, 1.0, 1.0)), 'alpha_min: expected 3 values, got 2'),
    (lambda: Plausibility(1.0, 1.0, (2.0, 0.0, 0.0), (1.0, 1.0, 1.0)),
     'alpha_min: must be <= alpha_max element by element (got [2.0, 0.0, 0.0] > [1.0, 1.0, 1.0])'),
    (lambda: Plausibility(0.0, 1.0, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)),
     'max_angle: must be > 0 and <= 1e+12 (got 0.0)'),
    (lambda: Plausibility(1e13, 1.0), 'max_angle: must be > 0 and <= 1e+12'),                # the node's ranges
    (lambda: Plausibility(1.0, 1e10), 'max_velocity: must be > 0 and <= 1e+09'),
    (lambda: Plausibility(alpha_max=(1.0, 1.0, 2e3)), 'alpha_max: must be >= -1000 and <= 1000 (got 2000.0)'),
    (lambda: Plausibility(alpha_min=(0.0, math.nan, 0.0)), 'alpha_min: must be finite (got nan)'),
    (lambda: ThrottledLog(-1.0), 'watchdog_log_period: must be >= 0 and <= 3600 (got -1.0)'),
    (lambda: ThrottledLog(1e4), 'watchdog_log_period: must be >= 0 and <= 3600 (got 10000.0)'),
])
def test_invalid_settings_name_what_is_wrong(make, word):
    with pytest.raises(ValueError, match=re.escape(word)):
        make()


def test_the_defaults_are_the_controller_nodes():
    # (WatchdogTimeouts' recovery_time was 0 by default, the node's 0.2; no caller relied on the 0.)
    assert WatchdogTimeouts() == WatchdogTimeouts(0.05, 0.2, 0.2)
    assert Plausibility() == Plausibility(1e4, 1e3, (-1.0, -1.0, -0.1), (10.0, 10.0, 1.0))
    assert Plausibility(alpha_min=[-1, -1, 0]).alpha_min == (-1.0, -1.0, 0.0)      # kept as a tuple of floats


def test_the_estimator_and_the_controller_class_a_stamp_step_alike():
    """Both stamp engines take the shared classification (rukf_ros.control.stamps): a repeated stamp and a small
    step back get the same verdict, with the same name, from the estimator's StampRules and the controller's
    StampTimeline."""
    from rukf_ros.control.stamps import DUPLICATE, OUT_OF_ORDER
    from rukf_ros.motor_estimator.stamp_rules import DROP, StampRules

    for step_ns, verdict in ((0, DUPLICATE), (-50_000_000, OUT_OF_ORDER), (-100_000_000, OUT_OF_ORDER)):
        rules = StampRules(time_jump_threshold=0.1, max_gap=30.0)
        rules.offer(10_000_000_000, 'first')
        assert rules.offer(10_000_000_000 + step_ns, 'next') == [(DROP, 'next', verdict)]
        timeline = StampTimeline(0.1, 3)
        timeline.admit(10_000_000_000, 10_000_000_000)
        assert timeline.admit(10_000_000_000 + step_ns, 10_001_000_000).verdict == verdict
