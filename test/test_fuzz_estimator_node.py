"""Property-based fuzzing of the rukf_estimator node in process: hypothesis (seeded, derandomised) drives the
node's subscription callbacks with serialized messages as they come off the wire: valid traffic from the
simulated plant interleaved with raw garbage bytes, malformed JointStates (NaN/Inf/huge values, empty,
long and mismatched arrays, duplicate and unicode names), stamps anywhere (0, negative, 2038, reordered,
jumps), wrong torques, bursts and silences. At least 10 000 messages per run (RUKF_FUZZ_SCALE=N runs N
times as many, the nightly size).

After every message: no exception escaped, everything published decodes, is finite and plausible, and the
encoder counters add up (received = published estimates + dropped by reason + held). After the abuse, a
clean stream gives estimates within the input rules' spec again."""
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ros_helpers import overrides

from rukf_ros.cdr import joint_state as jsc
from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.motor_estimator import input_rules as ir
from rukf_ros.nodes import topics
from rukf_ros.nodes.rukf_estimator import EstimatorNode

SCALE = int(os.environ.get('RUKF_FUZZ_SCALE', '1'))
EXAMPLES = 40 * SCALE
MIN_MESSAGES = 10_000 * SCALE
DT_NS = 1_000_000
JOINT = 'motor_joint'
TRAJECTORY = 16_000      # plant samples available to the valid traffic (an example uses < 14 000)
#: The clean stream after the abuse, and the samples at its end that must be within spec. Abuse that did not
#: reset the filter (a wrong torque it took, a silence bridged blind) leaves it to converge at its own rate
#: (the friction parameters), slower than the re-initialisation bound SETTLE_SAMPLES.
RECOVERY = 1200
CHECKED = 300


def _plant_trajectory(samples=TRAJECTORY):
    """Encoder angles, true angle and velocity, and the torque applied after each sample (shape (samples,))."""
    plant = MotorPlant(MotorParameters(), substep=2e-4)
    plant.reset(theta=0.0, omega=0.0)
    encoder = Encoder(4096)
    out = np.empty((samples, 4))
    for k in range(samples):
        torque = 1.2 * math.sin(2 * math.pi * k / 700.0) + 0.4 * math.sin(2 * math.pi * k / 90.0)
        out[k] = (float(encoder.measure(plant.theta)), plant.theta, plant.omega, torque)
        plant.advance(torque, DT_NS * 1e-9)
    return out


@pytest.fixture(scope='module')
def trajectory():
    return _plant_trajectory()


class Published:
    """Stands in for a publisher: keeps what the node publishes (serialized)."""

    def __init__(self):
        self.messages = []

    def publish(self, data):
        self.messages.append(bytes(data))

    def get_subscription_count(self):
        return 1


finite_or_not = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e308, -1e308, 1e30]))
stamps_anywhere = st.one_of(st.sampled_from([0, -1, 2_147_483_647 * 10 ** 9, 2_145_916_800 * 10 ** 9]),
                            st.integers(-2 ** 31 * 10 ** 9, (2 ** 31 - 1) * 10 ** 9))
names = st.one_of(st.just([JOINT]), st.just([JOINT, JOINT]), st.just([]),
                  st.lists(st.one_of(st.just(JOINT), st.text(max_size=12)), max_size=4))
malformed = st.tuples(stamps_anywhere, names, st.lists(finite_or_not, max_size=5), st.lists(finite_or_not, max_size=5),
                      st.lists(finite_or_not, max_size=5))
# Operations: each becomes one or more messages.
operations = st.lists(st.one_of(
    st.tuples(st.just('valid'), st.integers(1, 400)),                           # clean samples and commands
    # clean samples whose effort is NaN (ros2_control's missing interface): auto takes the commands
    st.tuples(st.just('nan_effort'), st.integers(1, 200)),
    # a burst lost (bridged by prediction), or the stream stops beyond max_gap (reset): stamps only
    st.tuples(st.just('silence'), st.one_of(st.integers(1, 2000), st.integers(31_000, 45_000))),
    st.tuples(st.just('garbage'), st.sampled_from(['encoder', 'torque']), st.binary(max_size=80)),
    st.tuples(st.just('malformed'), st.sampled_from(['encoder', 'torque']), malformed),
    st.tuples(st.just('stamp'), stamps_anywhere),                              # a good angle, any stamp
    st.tuples(st.just('reorder'), st.integers(1, 200)),                        # a sample from the recent past
    st.tuples(st.just('angle'), st.floats(-1e12, 1e12)),                       # an absurd angle, next stamp
    st.tuples(st.just('torque'), st.floats(-2e4, 2e4)),                        # a wrong command, next stamp
), min_size=5, max_size=30)


class Fuzzer:
    def __init__(self, node, trajectory):
        self.node, self.trajectory = node, trajectory
        self.k = 0              # next trajectory sample
        self.checked_friction = 0
        self.offset = 0         # ns added to the stamps (silences shift the stamps, not the plant)
        self.sent = 0
        self.estimates = node.estimate_pub
        self.friction = node.friction_pub
        self.checked = 0

    def encoder(self, data):
        self.node._on_encoder(data)
        self.sent += 1
        self.check()

    def torque(self, data):
        self.node._on_torque(data)
        self.sent += 1

    def valid(self, count, nan_effort=False):
        for _ in range(count):
            k = self.k
            angle, _, _, torque = self.trajectory[k]
            stamp = self.k * DT_NS + self.offset
            if self.k:
                self.torque(jsc.encode(stamp - DT_NS, [JOINT], effort=[float(self.trajectory[k - 1][3])]))
            not_reported = self.node.effort_not_reported
            self.encoder(jsc.encode(stamp, [JOINT], [float(angle)], effort=[math.nan] if nan_effort else []))
            assert self.node.effort_not_reported == not_reported + nan_effort    # taken, never dropped non_finite
            self.k += 1

    def check(self):
        """Everything published since the last check is finite and plausible; the counters add up."""
        node = self.node
        for data in self.estimates.messages[self.checked:]:
            m = jsc.decode(data)
            values = [*m.position, *m.velocity, *m.effort]
            assert len(values) == 6 and all(math.isfinite(v) for v in values)
            assert abs(m.velocity[0]) <= ir.OMEGA_LIMIT and min(m.position[1], m.velocity[1], m.effort[1]) >= 0
        for data in self.friction.messages[self.checked_friction:]:
            alpha = jsc.decode(data).position
            assert all(math.isfinite(v) for v in alpha) and all(abs(v) <= ir.ALPHA_LIMIT for v in alpha[:3])
        self.checked = len(self.estimates.messages)
        self.checked_friction = len(self.friction.messages)
        # every estimate has its friction estimate, but those made without a known torque (not published)
        assert len(self.friction.messages) == len(self.estimates.messages) - node.friction_withheld
        dropped = sum(n for key, n in node.counters.dropped.items() if key.startswith(topics.ENCODER + ':'))
        assert not node.pending
        assert node.counters.received[topics.ENCODER] == len(self.estimates.messages) + dropped + node.rules.held
        assert node.rules.received + sum(n for key, n in node.counters.dropped.items()
                                         if key.startswith(topics.ENCODER + ':')
                                         and key.split(':')[1] not in node.rules.dropped) == \
            node.counters.received[topics.ENCODER]

    def run(self, op):
        kind = op[0]
        if kind == 'valid':
            self.valid(op[1])
        elif kind == 'nan_effort':
            self.valid(op[1], nan_effort=True)
        elif kind == 'silence':
            self.offset += op[1] * DT_NS
        elif kind == 'garbage':
            (self.encoder if op[1] == 'encoder' else self.torque)(op[2])
        elif kind == 'malformed':
            stamp, joint_names, position, velocity, effort = op[2]
            data = jsc.encode(stamp, joint_names, position, velocity, effort)
            (self.encoder if op[1] == 'encoder' else self.torque)(data)
        elif kind == 'stamp':
            self.encoder(jsc.encode(op[1], [JOINT], [float(self.trajectory[self.k][0])]))
        elif kind == 'reorder':
            back = max(0, self.k - op[1])
            self.encoder(jsc.encode(back * DT_NS + self.offset, [JOINT], [float(self.trajectory[back][0])]))
        elif kind == 'angle':
            self.encoder(jsc.encode(self.k * DT_NS + self.offset, [JOINT], [op[1]]))
            self.k += 1
        elif kind == 'torque':
            self.torque(jsc.encode(max(0, self.k - 1) * DT_NS + self.offset, [JOINT], effort=[op[1]]))

    def recovers(self):
        """A clean stream after the abuse: its last CHECKED estimates within spec."""
        start = len(self.estimates.messages)
        first = self.k
        self.valid(RECOVERY)
        truth = {(first + i) * DT_NS + self.offset: self.trajectory[first + i] for i in range(RECOVERY)}
        late = []
        for data in self.estimates.messages[start:]:
            m = jsc.decode(data)
            row = truth.get(m.stamp_ns)
            if row is not None and (m.stamp_ns - first * DT_NS - self.offset) >= (RECOVERY - CHECKED) * DT_NS:
                late.append((abs(m.position[0] - row[1]), abs(m.velocity[0] - row[2])))
        assert len(late) >= CHECKED - 5, (len(late), self.node.rules.counts())
        worst = np.max(np.array(late), axis=0)
        assert worst[0] <= ir.SPEC['theta'] and worst[1] <= ir.SPEC['omega'], (worst, self.node.rules.counts())


def test_the_estimator_node_survives_fuzzed_input_and_recovers(ros_context, trajectory):
    total = {'messages': 0, 'examples': 0}

    @settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.function_scoped_fixture])
    @given(script=operations, estimator=st.sampled_from(['rukf', 'ukf']))
    def fuzz(script, estimator):
        node = EstimatorNode(context=ros_context, parameter_overrides=overrides(estimator=estimator, torque_wait=0.0))
        try:
            node.estimate_pub, node.friction_pub, node.window_pub = Published(), Published(), Published()
            fuzzer = Fuzzer(node, trajectory)
            fuzzer.valid(50)
            for op in script:
                fuzzer.run(op)
            fuzzer.recovers()
            level, message, values = node._report()
            assert math.isfinite(float(values['nis_mean'])) and math.isfinite(float(values['nis']))
            total['messages'] += fuzzer.sent
            total['examples'] += 1
        finally:
            node.destroy_node()

    fuzz()
    print(f'fuzzed the estimator node: {total}')
    assert total['examples'] >= EXAMPLES and total['messages'] >= MIN_MESSAGES, total
