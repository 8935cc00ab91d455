"""motor_sim: the simulated DC motor with Stribeck friction, its encoder, and (optionally) the clock.

Per sample ``k`` (stamp ``t_k = start + k / sample_rate``) it publishes ``/clock`` (if
``publish_clock``; only every ``clock_decimation``-th sample if that is > 1), the quantised angle on
``/motor/encoder`` and the true state on ``/motor/true_state`` (position theta, velocity omega,
effort = true friction torque), then integrates the plant (Filippov,
:class:`rukf_ros.dynamics.motor.MotorPlant`) to ``t_{k+1}`` under the latest torque command (zero-order
hold) plus an optional seeded torque disturbance.

Pacing, from ``real_time_factor``:

* ``> 0``: sample ``k`` goes out at its deadline ``k / (sample_rate * real_time_factor)`` on a monotonic
  wall-time grid (:class:`rukf_ros.nodes.pacer.Pacer`: the executor is served while the sample's command is
  awaited, then the loop sleeps to the deadline instead of relying on executor timeouts, which overshoot);
  the newest command (by stamp) that arrived by then is applied (a command for an older sample counts as
  late). A sample that goes out late keeps the grid (the loop catches up); one more than a period late skips
  the grid ahead with ``publish_clock`` (without, the stamps are wall time and must stay on it: the loop
  catches up however late). Late samples, their fraction, grid skips and lateness percentiles are in ``/diagnostics``
  and the stats line (``pacing``).
* ``<= 0``: lock-step, as fast as the graph keeps up: after sample ``k`` it waits for the torque
  command stamped ``t_k`` (at most ``command_timeout`` s of wall time; on timeout it holds the last
  torque and counts a late command). No sample is ever skipped.

Before the first sample it waits until the subscribers/publishers listed in
``wait_for_subscribers``/``wait_for_publishers`` (``"<topic>:<count>"``) are there -- for its own
topics counted as subscriptions matched to its writers, for the others as the graph shows them -- so
nothing is lost to discovery.

Like a real drive's command timeout (:class:`rukf_ros.dynamics.drive.CommandHold`): a command stamped
before the newest one received is ignored (``stale_commands``), one stamped more than ``max_command_age``
after the newest sample (before the first sample: after the start) too (``future_commands``), and when the
newest command answers a sample more than ``max_command_age`` (s of the drive's own time, the sample stamps)
before the sample about to be applied, the drive brakes until a recent one arrives: ``-timeout_brake_damping``
times its velocity measured from the encoder (the counts of the last two samples), clamped to ``max_torque``
-- a quick stop, so that a motor the graph lost control of at speed comes to rest instead of coasting on
(``command_timeouts``, ``timed_out_samples``; WARN on ``/diagnostics``); ``timeout_brake_damping: 0`` applies
zero torque instead. The encoder's effort reports the torque actually applied (the brake's while timed out).
In lock-step each sample waits for its own command, so this never engages there.

The plant shortens its substep where a light rotor under a large torque needs it
(:func:`rukf_ros.dynamics.motor.motor_max_substep`); a ``J`` so light for ``max_torque`` that a sample would
take more than :data:`MAX_PLANT_SUBSTEPS` substeps is refused (one line, exit code 2).

With ``duration > 0`` (s of simulated time) it stops by itself after the last sample's
command and exits with code 0. motor_sim never uses simulated time itself: it is the clock source.
With ``publish_clock`` its ``/diagnostics`` are stamped with the simulated time it publishes (the
time the rest of the graph runs on), else with its node clock.
"""
import math
import sys
import threading
import time

import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from rukf_ros.cdr import JointStateWriter, encode_clock
from rukf_ros.dynamics.drive import BRAKE_DAMPING, CommandHold
from rukf_ros.dynamics.encoder import COUNTS_PER_REV, Encoder
from rukf_ros.dynamics.motor import PLANT_SUBSTEP, MotorParameters, MotorPlant
from rukf_ros.nodes import diagnostics, topics
from rukf_ros.nodes.base import RukfNode
from rukf_ros.nodes.joint_state import BadMessage, read_joint_cdr
from rukf_ros.nodes.pacer import Pacer, tighten_timer_slack
from rukf_ros.nodes.parameters import ParameterSpec, specs_from_settings
from rukf_ros.nodes.qos import CLOCK_QOS, DATA_QOS
from rukf_ros.nodes.runtime import EXIT_FAILURE, run_node
from rukf_ros.nodes.topics import JOINT_STATE, Endpoint
from rukf_ros.settings import from_parameters

NODE_NAME = 'motor_sim'
LATENCY_WINDOW = 4096         # samples whose first command is still awaited for the latency figures
#: Most plant substeps per sample (about 3 ms of CPU): a light rotor under a large max_torque needs more
#: (dynamics.motor.motor_max_substep) and is refused at start-up instead of stalling the graph.
MAX_PLANT_SUBSTEPS = 2000

PARAMETERS = (
    ParameterSpec('joint_name', 'motor_joint', 'joint name in the JointState messages'),
    ParameterSpec('sample_rate', 1000.0, 'encoder sample rate', unit='Hz', minimum=1.0, maximum=100000.0),
    ParameterSpec('real_time_factor', 1.0, 'simulated seconds per wall second; <= 0: lock-step, '
                  'as fast as the estimator and controller answer', minimum=-1.0, maximum=1000.0,
                  runtime=True),
    ParameterSpec('publish_clock', True, 'publish /clock and stamp with simulated time from '
                  'start_time; false: stamp with this node\'s clock (a live graph)'),
    ParameterSpec('clock_decimation', 1, 'publish /clock with every this many-th sample (1 = every sample); '
                  'the other nodes then see time in steps of clock_decimation / sample_rate, which must stay '
                  'well below the controller\'s stale_timeout, and a recorder\'s receive times get as coarse',
                  minimum=1, maximum=10000),
    ParameterSpec('start_time', 0.0, 'simulated time of the first sample', unit='s', minimum=0.0,
                  maximum=1e9),
    ParameterSpec('duration', 0.0, 'simulated time to run, then exit; 0 = until stopped', unit='s',
                  minimum=0.0, maximum=1e7),
    ParameterSpec('command_timeout', 1.0, 'lock-step: how long to wait for the torque command '
                  'of a sample before holding the last one', unit='wall s', positive=True, maximum=3600.0,
                  runtime=True),
    ParameterSpec('max_command_age', 0.003, 'command timeout of the drive (on its own time, the sample '
                  'stamps): when the newest torque command answers a sample older than this, the drive brakes '
                  '(timeout_brake_damping) until a recent one arrives; commands older than the newest, or stamped '
                  'this far after the newest sample, are ignored; keep it plus one sample below the '
                  'controller\'s delay margin (6.1 ms for the default gains), or late commands make the loop '
                  'oscillate; '
                  '0 = apply the command received last whatever its stamp',
                  unit='s', minimum=0.0, maximum=3600.0, runtime=True),
    BRAKE_DAMPING,
    *specs_from_settings(MotorParameters),   # J, alpha, omega_s: the plant's truth, declared there
    PLANT_SUBSTEP,
    COUNTS_PER_REV,
    ParameterSpec('initial_theta', 0.0, 'initial angle', unit='rad', minimum=-1e6, maximum=1e6),
    ParameterSpec('initial_omega', 0.0, 'initial velocity', unit='rad/s', minimum=-1e4, maximum=1e4),
    ParameterSpec('max_torque', 50.0, 'actuator limit: larger commands are clamped to it '
                  '(and counted), so a wild command cannot blow the simulation up', unit='N m', positive=True,
                  maximum=1e6, runtime=True),
    ParameterSpec('disturbance_std', 0.005, 'std of a white torque disturbance held over each sample',
                  unit='N m', minimum=0.0, maximum=100.0, runtime=True),
    ParameterSpec('seed', 0, 'seed of the disturbance and of the encoder grid offset', minimum=0,
                  maximum=2**31 - 1),
    ParameterSpec('wait_for_subscribers', [], 'before the first sample, wait until each '
                  '"<topic>:<count>" has at least count subscribers in the graph'),
    ParameterSpec('wait_for_publishers', [], 'likewise for publishers ("<topic>:<count>")'),
    ParameterSpec('startup_timeout', 30.0, 'how long to wait for the graph before giving up '
                  '(exit code 1)', unit='wall s', positive=True, maximum=3600.0),
    ParameterSpec('settle_time', 0.2, 'how long to wait after the graph is complete, for the '
                  'remaining endpoint matches', unit='wall s', minimum=0.0, maximum=60.0),
    diagnostics.PERIOD_PARAMETER,
)

PUBLISHES = (
    Endpoint(topics.CLOCK, topics.CLOCK_TYPE, 'CLOCK_QOS', 'simulated time of every clock_decimation-th sample',
             when='publish_clock true'),
    Endpoint(topics.ENCODER, JOINT_STATE, 'DATA_QOS', 'position: the quantised angle (rad); effort: the torque '
             'applied over the interval before the sample (the clamped command in force; N m)'),
    Endpoint(topics.TRUE_STATE, JOINT_STATE, 'DATA_QOS',
             'position theta (rad), velocity omega (rad/s), effort: true friction torque (N m)'),
)
SUBSCRIBES = (
    Endpoint(topics.TORQUE_COMMAND, JOINT_STATE, 'DATA_QOS',
             'effort: the torque to apply (N m), held until the next command'),
)


def _graph_requirements(entries: list[str]) -> tuple[list[tuple[str, int]], str]:
    """``["/topic:2", ...]`` -> ``[("/topic", 2), ...]``, or a reason."""
    parsed = []
    for entry in entries:
        topic, sep, count = entry.rpartition(':')
        if not sep or not topic.startswith('/') or not count.isdigit():
            return [], f'"{entry}" is not "<absolute topic>:<count>"'
        parsed.append((topic, int(count)))
    return parsed, ''


def _check_graph_entries(values) -> str:
    for name in ('wait_for_subscribers', 'wait_for_publishers'):
        _, reason = _graph_requirements(values[name])
        if reason:
            return f"'{name}': {reason}"
    if values['substep'] > 1.0 / values['sample_rate']:
        return "'substep' must not exceed the sample period 1/'sample_rate'"
    return _check_plant(values)


def _check_plant(values) -> str:
    """Whether the plant can be integrated, thin-banded and stably, within MAX_PLANT_SUBSTEPS per sample
    under the largest torque it can get (max_torque, plus three disturbance stds)."""
    truth = from_parameters(MotorParameters, values)
    plant = MotorPlant(truth, substep=values['substep'])
    bound = values['max_torque'] + 3.0 * values['disturbance_std']
    needed = plant.substeps(1.0 / values['sample_rate'], bound)
    if needed <= MAX_PLANT_SUBSTEPS:
        return None
    if plant.substeps(1.0 / values['sample_rate'], 0.0) > MAX_PLANT_SUBSTEPS:
        return (f"'substep' {values['substep']:g} s takes more than {MAX_PLANT_SUBSTEPS} plant substeps per "
                f"sample at 'sample_rate' {values['sample_rate']:g} Hz")
    return (f"'J' {values['J']:g} kg m^2 is too light for 'max_torque' {values['max_torque']:g} N m: the plant "
            f"would need {needed:.3g} substeps per sample (at most {MAX_PLANT_SUBSTEPS}) to integrate it stably; "
            f"raise J or lower max_torque")


class MotorSimNode(RukfNode):
    NODE_NAME = NODE_NAME
    EVENTS_EXECUTOR = True
    DRIVES_LOOP = True
    PARAMETERS = PARAMETERS
    PUBLISHES = PUBLISHES
    SUBSCRIBES = SUBSCRIBES
    cross_check = staticmethod(_check_graph_entries)

    def __init__(self, *, context=None, parameter_overrides=None, cli_args=None):
        super().__init__(context=context, parameter_overrides=parameter_overrides, cli_args=cli_args)
        p = self.params
        self.joint = p['joint_name']
        self.period_ns = int(round(1e9 / p['sample_rate']))
        self.dt = self.period_ns * 1e-9
        self.truth = from_parameters(MotorParameters, p)
        self.plant = MotorPlant(self.truth, substep=p['substep'])
        self.plant.reset(theta=p['initial_theta'], omega=p['initial_omega'])
        self.encoder = Encoder(counts_per_rev=p['counts_per_rev'])
        self.rng = np.random.default_rng(p['seed'])
        # A random offset of the count grid, as in the offline experiment: quantisation errors differ
        # between seeds instead of starting exactly on a count.
        self.grid_offset = float(self.rng.uniform(0.0, self.encoder.resolution))

        self.encoder_pub = self.create_publisher(JointState, topics.ENCODER, DATA_QOS)
        self.true_pub = self.create_publisher(JointState, topics.TRUE_STATE, DATA_QOS)
        self.clock_pub = (self.create_publisher(Clock, topics.CLOCK, CLOCK_QOS)
                          if p['publish_clock'] else None)
        # Serialized in and out (raw=True, bytes): rclpy's message conversion is most of the cost
        # of a message at 1 kHz (rukf_ros.cdr).
        # The encoder reports, as a drive does, the torque it applied over the interval before the sample
        # (effort): the clamped command that was in force, not the disturbance.
        self.encoder_writer = JointStateWriter([self.joint], (1, 0, 1))
        self.true_writer = JointStateWriter([self.joint], (1, 1, 1))
        self.create_subscription(JointState, topics.TORQUE_COMMAND, self._on_command, DATA_QOS,
                                 raw=True)
        self.start_ns = int(round(p['start_time'] * 1e9))   # with publish_clock; else set by run
        self.clock_decimation = p['clock_decimation']

        self.torque = 0.0               # newest command by stamp, held between samples
        self.torque_stamp_ns = None     # its stamp
        # The drive's command rules: stale commands ignored, the brake once the newest is too old.
        self.hold = CommandHold(self._max_age_ns(), self.start_ns, brake_damping=p['timeout_brake_damping'])
        self.measured_velocity = 0.0    # rad/s from the encoder's last two samples: what the brake acts on
        self._last_angle = None
        self.sample = -1                # index of the last sample published
        self.sample_stamp_ns = None
        self.late_commands = 0
        self.command_latencies: list[float] = []   # wall s from publishing a sample to its command (paced)
        # Wall time of each recent sample's publication, by stamp, until its first command arrives: late commands
        # are timed too (timing only the command of the newest sample would count the on-time ones alone).
        self._published_walls: dict[int, float] = {}
        self.clamped_commands = 0
        # Paced: the wall-time deadline grid, its waits and lateness figures (rebuilt when real_time_factor changes).
        # Simulated stamps may lag the wall clock (the grid skips ahead past a stall); wall stamps must stay on it,
        # so a loop stamped with its node clock catches up instead.
        self.pacer = Pacer(self.period_ns, skip_ahead=self.clock_pub is not None)
        self.pacing_changed = threading.Event()
        self.wall_started = None
        self.wall_finished = None       # end of the sample loop (the flush on exit is not counted)
        self.wall_last_sample = None

    # -- parameters ---------------------------------------------------------------------------
    def _max_age_ns(self) -> int:
        return int(round(self.params['max_command_age'] * 1e9))

    def apply_parameters(self, changed: dict[str, object]) -> None:
        if 'real_time_factor' in changed:
            self.pacing_changed.set()
        if 'max_command_age' in changed or 'timeout_brake_damping' in changed:
            self.hold.configure(self._max_age_ns(), self.params['timeout_brake_damping'])

    # -- messages -----------------------------------------------------------------------------
    def _on_command(self, data: bytes) -> None:
        self.counters.received[topics.TORQUE_COMMAND] += 1
        try:
            stamp, effort = read_joint_cdr(data, self.joint, ('effort',))
        except BadMessage as bad:
            self.counters.drop(topics.TORQUE_COMMAND, bad.reason)
            return
        limit = self.params['max_torque']
        if abs(effort) > limit:
            self.clamped_commands += 1
            effort = math.copysign(limit, effort)
        if not self.hold.offer(stamp, effort, self.sample_stamp_ns):   # stale or from the future: counted
            return
        self.torque, self.torque_stamp_ns = effort, stamp
        published = self._published_walls.pop(stamp, None)
        if published is not None:
            # The first command answering a sample, on time or late: the graph's encoder -> command latency.
            self.command_latencies.append(time.monotonic() - published)

    def _publish_sample(self, k: int, stamp_ns: int, applied: float = 0.0) -> None:
        theta, omega = float(self.plant.theta), float(self.plant.omega)
        angle = float(self.encoder.measure(theta + self.grid_offset)) - self.grid_offset
        if self._last_angle is not None:
            self.measured_velocity = (angle - self._last_angle) / self.dt
        self._last_angle = angle
        if self.clock_pub is not None and k % self.clock_decimation == 0:
            self.clock_pub.publish(encode_clock(stamp_ns))
            self.counters.published[topics.CLOCK] += 1
        self.encoder_pub.publish(self.encoder_writer.encode(stamp_ns, angle, applied))
        self.counters.published[topics.ENCODER] += 1
        self.true_pub.publish(self.true_writer.encode(stamp_ns, theta, omega,
                                                      float(self.plant.friction_torque())))
        self.counters.published[topics.TRUE_STATE] += 1
        self.sample, self.sample_stamp_ns = k, stamp_ns
        self.wall_last_sample = time.monotonic()
        self._published_walls[stamp_ns] = self.wall_last_sample
        if len(self._published_walls) > LATENCY_WINDOW:       # a sample never answered: forget the oldest
            del self._published_walls[next(iter(self._published_walls))]

    # -- the loop -----------------------------------------------------------------------------
    def _wait_for_graph(self, executor, stop) -> bool:
        subs, _ = _graph_requirements(self.params['wait_for_subscribers'])
        pubs, _ = _graph_requirements(self.params['wait_for_publishers'])
        deadline = time.monotonic() + self.params['startup_timeout']

        own = {topics.ENCODER: self.encoder_pub, topics.TRUE_STATE: self.true_pub}
        if self.clock_pub is not None:
            own[topics.CLOCK] = self.clock_pub

        def subscribers(topic):
            # Our own topics: subscriptions matched to our writer (proof they will get sample 0);
            # others: what the graph shows.
            if topic in own:
                return own[topic].get_subscription_count()
            return self.count_subscribers(topic)

        def missing():
            return ([f'{t} has {subscribers(t)}/{n} subscribers'
                     for t, n in subs if subscribers(t) < n] +
                    [f'{t} has {self.count_publishers(t)}/{n} publishers'
                     for t, n in pubs if self.count_publishers(t) < n])

        waiting = missing()
        if waiting:     # said once: a node that seems to hang is waiting for these
            self.get_logger().info(f'waiting (at most startup_timeout {self.params["startup_timeout"]:g} s) '
                                   'before the first sample: ' + '; '.join(waiting))
        while missing():
            if stop.is_set():
                return False
            if time.monotonic() > deadline:
                self.get_logger().error('graph incomplete after startup_timeout: '
                                        + '; '.join(missing()))
                self.exit_code = EXIT_FAILURE
                return False
            executor.spin_once(timeout_sec=0.02)
        settle_end = time.monotonic() + self.params['settle_time']
        while time.monotonic() < settle_end and not stop.is_set():
            executor.spin_once(timeout_sec=max(0.0, settle_end - time.monotonic()))
        return not stop.is_set()

    def _last_sample_index(self):
        duration = self.params['duration']
        if duration <= 0:
            return None
        return max(0, int(round(duration / self.dt)) - 1)

    def _wait_for_command(self, executor, stop, stamp_ns: int) -> None:
        """Lock-step: spin until the command for ``stamp_ns`` is in (or the timeout)."""
        deadline = time.monotonic() + self.params['command_timeout']
        while self.torque_stamp_ns != stamp_ns and not stop.is_set():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            executor.spin_once(timeout_sec=min(remaining, 0.1))

    def _wall_period_ns(self, rtf: float) -> int:
        return int(round(self.period_ns / rtf))

    def _pace(self, executor, stop, stamp_ns: int) -> None:
        """Paced: serve the graph until sample ``stamp_ns``'s deadline on the wall-time grid (Pacer)."""
        self.pacer.wait(lambda timeout: executor.spin_once(timeout_sec=timeout),
                        lambda: self.torque_stamp_ns == stamp_ns,
                        lambda: stop.is_set() or self.pacing_changed.is_set())

    def run(self, executor, stop) -> None:
        if not self._wait_for_graph(executor, stop):
            self.done = True
            return
        last = self._last_sample_index()
        tighten_timer_slack()   # this thread's sleeps end on their deadline, not 50 us after
        # The grid starts at the instant the stamps start from: a first publish that takes milliseconds (a fresh
        # process's DDS) is then one late sample, not an offset between every wall stamp and its deadline.
        grid_origin_ns = time.monotonic_ns()
        if self.clock_pub is None:
            self.start_ns = self.get_clock().now().nanoseconds
        start_ns = self.start_ns
        self.hold.start_ns = start_ns
        self.wall_started = time.monotonic()
        k = 0
        self._publish_sample(0, start_ns)
        if self.params['real_time_factor'] > 0:
            self.pacer.start(self._wall_period_ns(self.params['real_time_factor']), origin_ns=grid_origin_ns)
        while not stop.is_set():
            stamp_ns = start_ns + k * self.period_ns
            rtf = self.params['real_time_factor']
            lock_step = rtf <= 0
            if lock_step or (last is not None and k == last):
                # The last sample's command is awaited in any mode, so its count is complete.
                self._wait_for_command(executor, stop, stamp_ns)
            if last is not None and k >= last:
                break
            if not lock_step:
                if self.pacing_changed.is_set():
                    self.pacing_changed.clear()
                    self.pacer.start(self._wall_period_ns(rtf))
                self._pace(executor, stop, stamp_ns)
                if self.pacing_changed.is_set():
                    continue
            elif self.pacing_changed.is_set():
                self.pacing_changed.clear()
            if stop.is_set():
                break
            if self.torque_stamp_ns != stamp_ns:
                self.late_commands += 1
            disturbance = (float(self.rng.normal(0.0, self.params['disturbance_std']))
                           if self.params['disturbance_std'] > 0 else 0.0)
            # The newest command, or the brake once it has timed out (max_command_age); the encoder's
            # effort reports what was applied.
            applied, timed_out = self.hold.apply(stamp_ns, self.measured_velocity)
            if timed_out:
                limit = self.params['max_torque']
                applied = min(max(applied, -limit), limit)
            self.plant.advance(applied + disturbance, self.dt)
            k += 1
            self._publish_sample(k, start_ns + k * self.period_ns, applied)
        self.wall_finished = time.monotonic()
        self.done = True

    # -- reporting ----------------------------------------------------------------------------
    def stamps_sim_time(self) -> bool:
        """Simulated time with publish_clock, else the node clock: composed nodes follow (shared_clock)."""
        return self.clock_pub is not None

    def diagnostics_stamp(self) -> int:
        """The simulated time of the newest sample (before the first: start_time) when this node
        drives /clock: the graph's time, as the other nodes stamp theirs."""
        if self.clock_pub is None:
            return super().diagnostics_stamp()
        return self.sample_stamp_ns if self.sample_stamp_ns is not None else self.start_ns

    def startup_summary(self) -> str:
        p = self.params
        pacing = ('lock-step' if p['real_time_factor'] <= 0
                  else f'real_time_factor {p["real_time_factor"]:g}')
        every = f' every {p["clock_decimation"]} samples' if p['clock_decimation'] > 1 else ''
        clock = (f'publishes /clock{every} from start_time {p["start_time"]:g} s' if self.clock_pub is not None
                 else 'stamps with its node clock (no /clock)')
        duration = f'{p["duration"]:g} s' if p['duration'] > 0 else 'until stopped'
        return (f'motor sim at {p["sample_rate"]:g} Hz, {pacing}, {duration}; {self._topic_summary()}; '
                f'clock: {clock}')

    def _report(self):
        samples = self.sample + 1
        wall = self._wall_running()
        sim = samples * self.dt
        level, message = diagnostics.OK, 'running'
        if self.wall_started is None:
            level, message = diagnostics.WARN, 'waiting for the graph'
        elif self.hold.timed_out:
            reaction = 'braking' if self.params['timeout_brake_damping'] else 'zero torque'
            level, message = diagnostics.WARN, f'torque commands timed out (max_command_age): {reaction}'
        elif self.late_commands:
            level, message = diagnostics.WARN, f'{self.late_commands} late torque commands'
        since = (time.monotonic() - self.wall_last_sample) if self.wall_last_sample else math.inf
        return level, message, {
            'samples': samples,
            'sim_time': sim,
            'sample_rate_achieved': samples / wall if wall > 0 else 0.0,
            'real_time_factor_achieved': sim / wall if wall > 0 else 0.0,
            'real_time_factor': self.params['real_time_factor'],
            'late_commands': self.late_commands,
            'clamped_commands': self.clamped_commands,
            'stale_commands': self.hold.stale_commands,
            'future_commands': self.hold.future_commands,
            'command_timeouts': self.hold.timeouts,
            'timed_out_samples': self.hold.timed_out_samples,
            'late_samples': self.pacer.late,
            'late_sample_fraction': self.pacer.report()['late_fraction'],
            'skipped_deadlines': self.pacer.skipped,
            'lateness_p99': (self.pacer.report().get('lateness') or {}).get('p99', 0.0),
            'torque': self.torque,
            'commands_dropped': self.counters.dropped_total(),
            'time_since_last_sample': since,
        }

    def _wall_running(self) -> float:
        """Wall seconds from the first sample to the last (or to now while running)."""
        if self.wall_started is None:
            return 0.0
        return (self.wall_finished or time.monotonic()) - self.wall_started

    def command_latency(self) -> dict:
        """p50/p99/max (s) of publishing a sample -> receiving its command, when paced; {} in lock-step
        (each sample waits for its command there: the figure would measure the graph's speed, not a delay)."""
        if self.params['real_time_factor'] <= 0 or not self.command_latencies:
            return {}
        values = np.asarray(self.command_latencies)
        p50, p99 = np.percentile(values, [50, 99])
        return {'p50': float(p50), 'p99': float(p99), 'max': float(values.max()), 'count': int(values.size)}

    def stats(self) -> dict:
        wall = self._wall_running()
        samples = self.sample + 1
        return self.counters.as_dict(
            self.get_name(), samples=samples, late_commands=self.late_commands,
            commands_due=max(0, samples - 1), lock_step=self.params['real_time_factor'] <= 0,
            command_latency=self.command_latency(),
            clamped_commands=self.clamped_commands, stale_commands=self.hold.stale_commands,
            future_commands=self.hold.future_commands,
            command_timeouts=self.hold.timeouts, timed_out_samples=self.hold.timed_out_samples,
            pacing=self.pacer.report() if self.pacer.samples else {}, wall_time=wall, sim_time=samples * self.dt,
            truth={'J': self.truth.J, 'alpha': list(self.params['alpha']),
                   'omega_s': self.params['omega_s']})


def main(args=None) -> int:
    return run_node(MotorSimNode, args)


if __name__ == '__main__':
    sys.exit(main())
