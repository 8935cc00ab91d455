"""Property-based fuzzing of the controller's and motor_sim's callbacks, in process.

Hypothesis generates programs of abuse -- NaN/Inf/huge/subnormal values, empty, long and mismatched
arrays, duplicate and unicode names, stamps anywhere (0, negative, out of range, 2038, reordered,
jumps), a second estimator on other stamps, bursts, silences, node-clock jumps, raw garbage and
damaged messages -- interleaved with valid traffic, then a clean stream. The serialized messages go
straight to the subscription callbacks (test/node_driver.py: no DDS round trip), so each CI run feeds
each node at least ``RUKF_FUZZ_MESSAGES`` (10 000) messages in a few seconds. Seeded: hypothesis runs
derandomized, without its example database, so every run feeds the same messages; a nightly-size run
is ``RUKF_FUZZ_MESSAGES=1000000``.

Checked after every message and every watchdog tick: no exception escapes; everything published is
finite and the torque within its limit; received = used + dropped by reason, per topic, and every used
estimate is commanded once; an estimate stamped more than max_estimate_age before the node clock is
commanded zero torque; the watchdog stage follows the time since the last used fresh estimate arrived
on the node clock (zero torque commanded past zero_torque_timeout, no compensation past
stale_timeout); warnings stay throttled. After the abuse a clean stream is used again and commanded by
the law, computed here.
"""
import math
import os
import random
import struct
import time

from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from node_driver import Published, Warnings, command_bytes, estimate_bytes, friction_bytes, joint_state_bytes, set_clock
from ros_helpers import declared_default, overrides
from test_node_controller import KD, KP, LIMIT, WS, J, reference

from rukf_ros.nodes import topics
from rukf_ros.nodes.controller import PARAMETERS, ControllerNode
from rukf_ros.nodes.motor_sim import PARAMETERS as SIM_PARAMETERS
from rukf_ros.nodes.motor_sim import MotorSimNode

MESSAGES = int(os.environ.get('RUKF_FUZZ_MESSAGES', '10000'))
MS = 1_000_000
S = 1000 * MS
SEC_MAX = 2**31 - 1                       # the last second a ROS stamp can hold: 2038-01-19
STALE, ZERO = 0.05, 0.2                   # the controller's default timeouts (s)
# The controller's default max_estimate_age.
MAX_ESTIMATE_AGE_NS = round(declared_default(PARAMETERS, 'max_estimate_age') * 1e9)
# motor_sim's default max_command_age.
MAX_COMMAND_AGE_NS = round(declared_default(SIM_PARAMETERS, 'max_command_age') * 1e9)



def fuzz_settings(min_per_example: int):
    """Derandomized, no example database; enough examples for ``MESSAGES`` messages when each
    program feeds at least ``min_per_example``."""
    # No shrinking: a program of hundreds of messages takes minutes to shrink; the failing one is
    # printed whole (and reproducible with the printed blob).
    return settings(max_examples=max(5, math.ceil(MESSAGES / min_per_example)), derandomize=True,
                    database=None, deadline=None, print_blob=True,
                    phases=(Phase.explicit, Phase.generate),
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


KINDS = ('stream', 'burst', 'silence', 'values', 'arrays', 'stamps', 'garbage', 'two_estimators',
         'clock', 'friction')

values = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, 1e4, 1.0001e4, 1e3, -1000.5,
                                    10.0, -1.0, -0.1, 1.0, 0.3, 0.2, 0.02]))
names = st.one_of(st.sampled_from(['motor_joint', 'motor_joint_std', 'alpha0', 'alpha1', 'alpha2',
                                   'alpha0_std', 'wheel', 'Motor_Joint', 'motor_joint ', 'ålpha0',
                                   '电机', 'motor_joint\u200b', 'x' * 300]),
                  # An explicit alphabet: hypothesis's full-unicode tables cost seconds to build.
                  st.text(alphabet='am_oj0 tr\x00\té电机ß\u200b\U0001f916', min_size=1, max_size=12))
# Stamps as offsets from the node clock (ns) or absolute (sec, nanosec) fields.
stamps = st.one_of(
    st.sampled_from([-1000 * S, -S // 5, -S // 20, -MS, 0, MS, S // 20, S // 5, 3 * S, 1000 * S]),
    st.integers(-10**13, 10**13),
    st.tuples(st.sampled_from([0, -1, -2**31, 1, SEC_MAX, SEC_MAX - 1, 1_700_000_000]),
              st.sampled_from([0, 1, 999_999_999, 1_000_000_000, 2**32 - 1])))
segment = st.fixed_dictionaries({
    'kind': st.sampled_from(KINDS),
    'count': st.integers(3, 40),
    'values': st.lists(values, min_size=1, max_size=8),
    'names': st.lists(names, min_size=1, max_size=6),
    'stamps': st.lists(stamps, min_size=1, max_size=6),
    'garbage': st.lists(st.binary(max_size=200), min_size=1, max_size=4),
})
program = st.fixed_dictionaries({
    # An estimate before the normal start (a stray: ros2 topic pub's 0, 2038, ...) or none.
    'first': st.one_of(st.none(), st.just((0, 0)), stamps),
    'segments': st.lists(segment, min_size=2, max_size=12),
    'seed': st.integers(0, 2**32 - 1),     # of the cheap choices within a segment
    'jump_confirmations': st.integers(1, 4),
    'recovery_time': st.sampled_from([0.0, 0.05, 0.2]),
})


def law(t, theta, omega, alpha):
    """The controller's command, by hand (default gains)."""
    theta_r, omega_r, alpha_r = reference(t)
    u = J * alpha_r + KP * (theta_r - theta) + KD * (omega_r - omega)
    if omega != 0.0:
        a0, a1, a2 = alpha
        u += (a0 + a1 * math.exp(-(omega / WS) ** 2)) * math.copysign(1.0, omega) + a2 * omega
    return min(max(u, -LIMIT), LIMIT)


def _split(stamp_ns):
    sec, nanosec = divmod(stamp_ns, S)
    return max(-2**31, min(SEC_MAX, sec)), nanosec


def _damaged(rng, data: bytes) -> bytes:
    """A valid message truncated, bit-flipped, grown or with another encapsulation header."""
    how = rng.randrange(4)
    if how == 0:
        return data[:rng.randrange(len(data))]
    if how == 1:
        data = bytearray(data)
        for _ in range(rng.randint(1, 4)):
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        return bytes(data)
    if how == 2:
        return data + bytes(rng.randrange(256) for _ in range(rng.randint(1, 64)))
    return b'\x00\x00' + data[2:]


class ControllerDriver:
    """Feeds one controller and checks the invariants after every call."""

    def __init__(self, node):
        self.node = node
        self.commands = Published(node.command_pub)
        self.references = Published(node.reference_pub)
        self.warnings = Warnings(node)
        self.clock = 10 * S
        self.arrival = None          # node clock when the last used estimate arrived (the oracle)
        self.last_valid = self.clock
        self.messages = 0
        self.checked = 0
        set_clock(node, self.clock)

    # -- the oracle ---------------------------------------------------------------------------
    def _check(self):
        node, counters = self.node, self.node.counters
        for topic in (topics.STATE_ESTIMATE, topics.FRICTION_PARAMETERS):
            dropped = sum(n for key, n in counters.dropped.items() if key.startswith(topic + ':'))
            assert counters.received[topic] == node.used[topic] + dropped, (topic, counters, node.used)
        assert counters.published[topics.TORQUE_COMMAND] == \
            node.used[topics.STATE_ESTIMATE] - (node.pending is not None)
        for *_, effort in self.commands.messages[self.checked:]:
            assert len(effort) == 1 and math.isfinite(effort[0]) and abs(effort[0]) <= LIMIT, effort
        for _, _, position, velocity, effort in self.references.messages[self.checked:]:
            assert all(math.isfinite(v) for v in (*position, *velocity, *effort))
        assert len(self.references) == len(self.commands)
        self.checked = len(self.commands)

    def _rewind(self):
        if self.arrival is not None and self.clock < self.arrival:
            self.arrival = self.clock

    # -- inputs -------------------------------------------------------------------------------
    def estimate(self, data: bytes):
        used = self.node.used[topics.STATE_ESTIMATE]
        self.node._on_estimate(data)
        self.messages += 1
        if self.node.used[topics.STATE_ESTIMATE] > used:
            self._rewind()
            assert data[:2] == b'\x00\x01'              # used: a valid little-endian CDR message
            sec, nanosec = struct.unpack_from('<iI', data, 4)
            if self.clock - (sec * S + nanosec) > MAX_ESTIMATE_AGE_NS:   # too old to act on: zero torque
                assert self.node.mode == 'zero_torque' and self.commands[-1][4] == (0.0,)
                assert self.commands[-1][0] == sec * S + nanosec
            else:
                self.arrival = self.clock
                assert self.node.mode != 'zero_torque'
        self._check()

    def friction(self, data: bytes):
        self.node._on_friction(data)
        self.messages += 1
        self._check()

    def tick(self):
        self._rewind()
        count = len(self.commands)
        self.node._on_watchdog()
        age = math.inf if self.arrival is None else (self.clock - self.arrival) / S
        if self.arrival is None:
            assert len(self.commands) == count
        elif age > STALE:
            assert self.node.mode != 'normal'
            assert len(self.commands) == count + 1 and self.commands[-1][0] == self.clock
            if age > ZERO:
                assert self.node.mode == 'zero_torque' and self.commands[-1][4] == (0.0,)
        else:   # fresh: no watchdog command (a degraded stage is left only by an estimate)
            assert len(self.commands) == count
        self._check()

    def advance(self, ns: int, ticks: int = 1):
        self.clock = max(0, self.clock + ns)
        set_clock(self.node, self.clock)
        for _ in range(ticks):
            self.tick()

    def valid(self, stamp=None, alpha=(0.3, 0.2, 0.02), theta=0.01, omega=0.5, friction=True):
        stamp = self.clock if stamp is None else stamp
        if friction:
            self.friction(friction_bytes(stamp, alpha))
        self.estimate(estimate_bytes(stamp, theta, omega))

    # -- the abuse ----------------------------------------------------------------------------
    def run(self, seg, rng):
        kind, count = seg['kind'], seg['count']
        pick = rng.choice
        for _ in range(count):
            if kind == 'stream':
                self.advance(MS)
                self.valid(friction=rng.random() < 0.8)
                self.last_valid = self.clock
            elif kind == 'burst':
                self.last_valid += MS
                self.valid(stamp=self.last_valid, friction=rng.random() < 0.5)
            elif kind == 'silence':
                gap = pick([30, 60, 150, 250, 1000, 3000]) * MS
                steps = min(300, gap // (10 * MS))
                for _ in range(steps):
                    self.advance(gap // steps)
                break
            elif kind == 'values':
                self.advance(MS)
                v = seg['values']
                self.friction(friction_bytes(self.clock, (pick(v), pick(v), pick(v))))
                self.estimate(joint_state_bytes(*_split(self.clock), ['motor_joint', 'motor_joint_std'],
                                                [pick(v), pick(v)], [pick(v), pick(v)],
                                                [pick(v)] * rng.randrange(3)))
            elif kind == 'arrays':
                joint_names = [pick(seg['names']) for _ in range(rng.randrange(0, 6))]
                if rng.random() < 0.3:
                    joint_names = ['motor_joint'] * rng.randint(1, 3) + joint_names
                sizes = [max(0, len(joint_names) + rng.randint(-2, 2)) for _ in range(3)]
                if rng.random() < 0.1:
                    sizes[rng.randrange(3)] = rng.randint(100, 2000)
                arrays = [[rng.uniform(-1, 1) for _ in range(n)] for n in sizes]
                data = joint_state_bytes(*_split(self.clock + MS), joint_names, *arrays)
                (self.estimate if rng.random() < 0.6 else self.friction)(data)
            elif kind == 'stamps':
                stamp = pick(seg['stamps'])
                sec, nanosec = stamp if isinstance(stamp, tuple) else _split(self.clock + stamp)
                if rng.random() < 0.3:
                    self.friction(joint_state_bytes(sec, nanosec, ['alpha0', 'alpha1', 'alpha2'],
                                                    [0.3, 0.2, 0.02]))
                self.estimate(joint_state_bytes(sec, nanosec, ['motor_joint'], [0.01], [0.5]))
                if rng.random() < 0.3:      # reordered: a recent stamp again
                    self.estimate(estimate_bytes(self.last_valid - rng.randrange(0, 5) * MS, 0.0, 0.1))
            elif kind == 'garbage':
                data = pick(seg['garbage'])
                if rng.random() < 0.5:
                    data = _damaged(rng, pick([estimate_bytes(self.clock, 0.1, 0.2),
                                               friction_bytes(self.clock)]))
                (self.estimate if rng.random() < 0.5 else self.friction)(data)
            elif kind == 'two_estimators':
                self.advance(MS)
                self.valid()
                self.last_valid = self.clock
                other = self.clock + pick([-500 * S, -S, 3 * S, 7 * S // 10])
                self.valid(stamp=max(0, other), alpha=(0.5, 0.1, 0.01), theta=-0.2)
            elif kind == 'clock':
                self.advance(pick([-100 * S, -S, -S // 10, -MS, 5 * MS, S, 100 * S]))
                self.valid(friction=rng.random() < 0.5)
            elif kind == 'friction':
                v = seg['values']
                alpha_names = rng.sample(['alpha0', 'alpha1', 'alpha2', 'alpha1', pick(seg['names'])],
                                         rng.randint(1, 5))
                stamp = pick(seg['stamps'])
                sec, nanosec = stamp if isinstance(stamp, tuple) else _split(self.clock + stamp)
                self.friction(joint_state_bytes(sec, nanosec, alpha_names,
                                                [pick(v) for _ in alpha_names]))
            if rng.random() < 0.1:
                self.node._on_alpha_timer()

    def clean_stream(self, alpha=(0.25, 0.15, 0.015)):
        """Valid estimates 1 ms apart until the last 50 were all used in the normal stage."""
        self.clock += S
        used_in_a_row = 0
        for k in range(1000):
            self.advance(MS)
            theta, omega = 0.001 * math.sin(k / 30), 0.3 * math.cos(k / 30) + 0.05
            before = self.node.used[topics.STATE_ESTIMATE]
            self.valid(alpha=alpha, theta=theta, omega=omega)
            fresh = self.node.used[topics.STATE_ESTIMATE] > before and self.node.mode == 'normal'
            used_in_a_row = used_in_a_row + 1 if fresh else 0
            if used_in_a_row >= 50:
                break
        assert used_in_a_row >= 50, (self.node.mode, dict(self.node.counters.dropped))
        stamp, _, _, _, effort = self.commands[-1]
        assert stamp == self.clock
        t = (stamp - self.node.timeline.origin_ns) / S
        assert abs(effort[0] - law(t, theta, omega, alpha)) <= 1e-6 * max(1.0, abs(effort[0]))


def test_controller_survives_fuzzed_input(ros_context):
    fed = []

    @fuzz_settings(150)   # 20 valid estimates first, 50 at least in the clean stream, each with alpha
    @given(program)
    def run(case):
        node = ControllerNode(context=ros_context, parameter_overrides=overrides(
            use_sim_time=True, alpha_wait=0.0, jump_confirmations=case['jump_confirmations'],
            recovery_time=case['recovery_time']))
        try:
            driver = ControllerDriver(node)
            rng = random.Random(case['seed'])
            started = time.monotonic()
            stray_is_origin = False
            if case['first'] is not None:
                first = case['first']
                sec, nanosec = first if isinstance(first, tuple) else _split(driver.clock + first)
                driver.estimate(joint_state_bytes(sec, nanosec, ['motor_joint'], [0.01], [0.5]))
                # Used, and on the clock or continued by the next (1 ms later on a clock 1 ms on, within the
                # default time_jump_threshold 0.1 s): a real first estimate, the origin of the reference.
                step = driver.clock + MS - (sec * S + nanosec)
                stray_is_origin = node.used[topics.STATE_ESTIMATE] == 1 and (
                    abs(driver.clock - (sec * S + nanosec)) <= MAX_ESTIMATE_AGE_NS or 0 < step <= S // 10 + MS)
            for k in range(20):            # a normal start
                driver.advance(MS)
                driver.valid()
                if k == 0 and not stray_is_origin:   # a stray before it never shifts the reference
                    assert node.timeline.origin_ns == driver.clock, (case['first'], node.timeline.origin_ns)
            driver.last_valid = driver.clock
            for seg in case['segments']:
                driver.run(seg, rng)
            driver.clean_stream()
            # Logging throttled: per watchdog_log_period (5 wall s), one watchdog line and one restart line.
            periods = 1 + math.ceil((time.monotonic() - started) / 5.0)
            assert len(driver.warnings.lines) <= 2 * periods, driver.warnings.lines
            fed.append(driver.messages)
        finally:
            node.destroy_node()

    run()
    print(f'controller: {sum(fed)} messages in {len(fed)} programs')
    assert sum(fed) >= MESSAGES, (sum(fed), len(fed))


# -- motor_sim -------------------------------------------------------------------------------------

MAX_TORQUE = 50.0
motor_segment = st.fixed_dictionaries({
    'kind': st.sampled_from(('valid', 'values', 'arrays', 'stamps', 'garbage')),
    'count': st.integers(50, 200),
    'values': st.lists(values, min_size=1, max_size=8),
    'names': st.lists(names, min_size=1, max_size=6),
    'stamps': st.lists(stamps, min_size=1, max_size=6),
    'garbage': st.lists(st.binary(max_size=200), min_size=1, max_size=4),
})
motor_program = st.fixed_dictionaries({
    # Commands that reach the drive before its first sample (a stray in 2038 first: it used to lock the drive).
    'before_first': st.lists(stamps, max_size=6),
    'segments': st.lists(motor_segment, min_size=4, max_size=12),
    'seed': st.integers(0, 2**32 - 1),     # of the cheap choices within a segment
})


def test_motor_sim_survives_fuzzed_commands(ros_context):
    fed = []

    @fuzz_settings(220)   # 4 segments of 50 at least, then 20 valid
    @given(motor_program)
    def run(case):
        node = MotorSimNode(context=ros_context)
        rng = random.Random(case['seed'])
        count = 0
        try:
            def send(data, stamp=None, effort=None):
                """One command; it is either dropped (counted) or applied, clamped to the limit."""
                nonlocal count
                dropped = node.counters.dropped_total()
                newest, stale, future = node.torque_stamp_ns, node.hold.stale_commands, node.hold.future_commands
                node._on_command(data)
                count += 1
                assert node.counters.received[topics.TORQUE_COMMAND] == count
                assert math.isfinite(node.torque) and abs(node.torque) <= MAX_TORQUE
                # Before the first sample the drive's start stands in for its newest sample.
                newest_sample = node.hold.start_ns if node.sample_stamp_ns is None else node.sample_stamp_ns
                if node.counters.dropped_total() == dropped and stamp is not None:
                    if stamp - newest_sample > MAX_COMMAND_AGE_NS:   # answers no sample: refused
                        assert node.hold.future_commands == future + 1 and node.torque_stamp_ns == newest
                    elif newest is not None and stamp < newest:    # older than the newest: ignored
                        assert node.hold.stale_commands == stale + 1 and node.torque_stamp_ns == newest
                    else:
                        assert node.torque_stamp_ns == stamp
                        assert node.torque == max(-MAX_TORQUE, min(MAX_TORQUE, effort))
                if effort is not None and not math.isfinite(effort):
                    assert node.counters.dropped_total() == dropped + 1

            assert node.sample_stamp_ns is None
            for raw in [(SEC_MAX, 0)] + case['before_first']:
                sec, nanosec = raw if isinstance(raw, tuple) else _split(node.hold.start_ns + raw)
                valid = sec >= 0 and nanosec < S
                effort = rng.uniform(-100, 100)
                send(joint_state_bytes(sec, nanosec, ['motor_joint'], effort=[effort]),
                     sec * S + nanosec if valid else None, effort if valid else None)
            stamp = 10 * S
            for seg in case['segments']:
                v = seg['values']
                for _ in range(seg['count']):
                    stamp += MS
                    node.sample_stamp_ns = stamp     # the drive has published the sample of this stamp
                    kind = seg['kind']
                    if kind == 'valid':
                        effort = rng.uniform(-10, 10)
                        send(command_bytes(stamp, effort), stamp, effort)
                    elif kind == 'values':
                        effort = rng.choice(v)
                        send(command_bytes(stamp, effort), stamp, effort)
                    elif kind == 'arrays':
                        joint_names = [rng.choice(seg['names']) for _ in range(rng.randrange(6))]
                        sizes = [max(0, len(joint_names) + rng.randint(-2, 2)) for _ in range(3)]
                        arrays = [[rng.choice(v) for _ in range(n)] for n in sizes]
                        send(joint_state_bytes(*_split(stamp), joint_names, *arrays))
                    elif kind == 'stamps':
                        raw = rng.choice(seg['stamps'])
                        sec, nanosec = raw if isinstance(raw, tuple) else _split(stamp + raw)
                        valid = sec >= 0 and nanosec < S
                        effort = rng.uniform(-100, 100)
                        send(joint_state_bytes(sec, nanosec, ['motor_joint'], effort=[effort]),
                             sec * S + nanosec if valid else None, effort if valid else None)
                    else:
                        data = rng.choice(seg['garbage'])
                        if rng.random() < 0.5:
                            data = _damaged(rng, command_bytes(stamp, 1.0))
                        send(data)
            for k in range(20):             # a clean stream is applied again
                stamp += MS
                node.sample_stamp_ns = stamp
                send(command_bytes(stamp, 0.1 * k), stamp, 0.1 * k)
            assert node.torque_stamp_ns == stamp and node.torque == 0.1 * 19
            fed.append(count)
        finally:
            node.destroy_node()

    run()
    print(f'motor_sim: {sum(fed)} messages in {len(fed)} programs')
    assert sum(fed) >= MESSAGES, (sum(fed), len(fed))
