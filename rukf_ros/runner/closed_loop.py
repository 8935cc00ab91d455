"""rukf-closed-loop: the whole simulated closed loop as separate ROS 2 processes, then a summary.

    rukf-closed-loop                         # 60 s of simulated time, lock-step, RUKF h=4, recorded
    rukf-closed-loop --duration 10 --estimator ukf --no-record
    rukf-closed-loop --real-time-factor 1.0  # paced at wall-clock speed, for use with a live graph
    rukf-closed-loop --set controller.kp=50.0 --set rukf_estimator.omega_s=0.01

Order of events (no launch files here, this is the launch): an in-process monitor (true state and
reference, for the tracking error), the recorder (when rukf_ros.nodes.recorder exists and not
``--no-record``), rukf_estimator and controller start first; once the monitor is matched to the
controller, motor_sim starts and itself waits until every expected subscriber is matched to its
writers and the graph shows the other expected endpoints, so no sample is lost to discovery.
motor_sim drives ``/clock`` and stops by
itself after ``--duration`` simulated seconds; then the others get time to drain and are stopped with
SIGINT (recorder last). Each prints its ``RUKF_STATS`` line, which the summary uses: tracking RMS,
final alpha estimate against the truth, messages published/received per topic (losses reported) and
where the recording went. Exit code 0 only if every node exited with 0 and nothing was lost.

Output: ``runs/<timestamp>/`` (``--output``) holds ``bag/`` (the recording), ``logs/`` (each node's
stdout/stderr) and ``summary.json``.
"""
import argparse
import importlib.util
import json
import math
import shlex
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Dict, List, Optional

from rukf_ros.runner.processes import NodeProcess, child_environment, node_command
from rukf_ros.nodes import topics

NODES = ('rukf_estimator', 'controller', 'motor_sim')
LOCK_STEP_COMMAND_TIMEOUT = 10.0   # wall s motor_sim waits for a torque command
MONITOR = 'closed_loop_monitor'
#: Topics whose every message must reach every subscriber (the clock is sampled, not counted).
COUNTED = (topics.ENCODER, topics.TRUE_STATE, topics.TORQUE_COMMAND, topics.STATE_ESTIMATE,
           topics.FRICTION_PARAMETERS, topics.REFERENCE)


def config_dir() -> Path:
    """The installed ``share/rukf_ros/config`` if the ament index has it, else the source tree's."""
    try:
        from ament_index_python.packages import get_package_share_directory
        installed = Path(get_package_share_directory('rukf_ros')) / 'config'
        if installed.is_dir():
            return installed
    except Exception:  # not on an AMENT_PREFIX_PATH: running from the source tree / venv
        pass
    return Path(__file__).resolve().parents[2] / 'config'


def recorder_available() -> bool:
    return importlib.util.find_spec('rukf_ros.nodes.recorder') is not None


def parse_settings(items: List[str]) -> Dict[str, Dict[str, str]]:
    """``["controller.kp=50", ...]`` -> ``{"controller": {"kp": "50"}}`` (values stay ROS YAML)."""
    settings: Dict[str, Dict[str, str]] = {}
    for item in items:
        key, sep, value = item.partition('=')
        node, dot, name = key.partition('.')
        if not sep or not dot or node not in NODES + ('recorder',) or not name:
            raise SystemExit(f'rukf-closed-loop: --set expects <node>.<parameter>=<value> with node '
                             f'one of {", ".join(NODES + ("recorder",))}, got {item!r}')
        settings.setdefault(node, {})[name] = value
    return settings


def parse_prefixes(items: List[str]) -> Dict[str, List[str]]:
    """``["motor_sim=ip netns exec host_a", ...]`` -> ``{"motor_sim": ["ip", "netns", "exec", "host_a"]}``.

    A prefix is put before a node's command line, as launch's ``prefix`` does: ``ssh robot``, ``ip netns exec``,
    ``taskset -c 1``, ``nice -n 5`` or a debugger.
    """
    prefixes: Dict[str, List[str]] = {}
    for item in items:
        node, sep, command = item.partition('=')
        words = shlex.split(command) if sep else []
        if node not in NODES + ('recorder',) or not words:
            raise SystemExit(f'rukf-closed-loop: --prefix expects <node>=<command> with node one of '
                             f'{", ".join(NODES + ("recorder",))} and a command, got {item!r}')
        prefixes[node] = words
    return prefixes


def _declared_defaults(node: str) -> Dict[str, object]:
    if node == 'motor_sim':
        from rukf_ros.nodes.motor_sim import PARAMETERS
    elif node == 'rukf_estimator':
        from rukf_ros.nodes.rukf_estimator import CONFIG_PARAMETERS, NODE_PARAMETERS
        PARAMETERS = CONFIG_PARAMETERS + NODE_PARAMETERS
    elif node == 'controller':
        from rukf_ros.nodes.controller import PARAMETERS
    else:
        return {}
    return {spec.name: spec.default for spec in PARAMETERS}


def _as_declared(node: str, name: str, value: str) -> str:
    """``--set controller.kp=50`` means 50.0: ROS would reject an integer for a double."""
    if isinstance(_declared_defaults(node).get(name), float):
        try:
            int(value)
        except ValueError:
            return value
        return value + '.0'
    return value


class _Raw(str):
    """A parameter value passed to ``-p`` verbatim."""


def _expected_graph(record: bool, sim_time: bool):
    """What motor_sim must see before its first sample: subscribers and publishers per topic."""
    rec = 1 if record else 0
    subscribers = {
        topics.ENCODER: 1 + rec,                     # estimator
        topics.TRUE_STATE: 1 + rec,                  # monitor
        topics.TORQUE_COMMAND: 2 + rec,              # motor_sim, estimator
        topics.STATE_ESTIMATE: 1 + rec,              # controller
        topics.FRICTION_PARAMETERS: 1 + rec,         # controller
        topics.REFERENCE: 1 + rec,                   # monitor
    }
    if sim_time:
        subscribers[topics.CLOCK] = 2 + rec          # the time sources of estimator and controller
    publishers = {topics.TORQUE_COMMAND: 1, topics.STATE_ESTIMATE: 1,
                  topics.FRICTION_PARAMETERS: 1, topics.REFERENCE: 1}
    return ([f'{t}:{n}' for t, n in subscribers.items()],
            [f'{t}:{n}' for t, n in publishers.items()])


class Monitor:
    """In-process subscriber for the tracking error: true state and reference, matched by stamp.

    Only these two topics, to keep the runner's share of the CPU small; the estimates' figures come
    from the estimator's stats line.
    """

    def __init__(self):
        import rclpy
        from rclpy.event_handler import SubscriptionEventCallbacks
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState

        from rukf_ros.nodes.cdr import decode_joint_state
        from rukf_ros.nodes.joint_state import BadMessage
        from rukf_ros.nodes.qos import DATA_QOS
        from rukf_ros.nodes.runtime import make_executor

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(MONITOR, context=self.context)
        self.received = {topics.TRUE_STATE: 0, topics.REFERENCE: 0}
        self.truth: Dict[int, float] = {}
        self.reference: Dict[int, float] = {}
        self.latest_stamp = 0

        def store(topic, table):
            def callback(data):
                self.received[topic] += 1
                try:
                    sec, nanosec, _, position, _, _ = decode_joint_state(data)
                except BadMessage:
                    return
                stamp = sec * 1_000_000_000 + nanosec
                table[stamp] = position[0] if position else math.nan
                self.latest_stamp = max(self.latest_stamp, stamp)
            return callback

        # Publishers matched to our readers, per topic: the runner starts motor_sim only once the
        # controller's reference publisher is matched, so the first samples are not lost to us.
        self.matched = {topics.TRUE_STATE: 0, topics.REFERENCE: 0}

        def on_matched(topic):
            def callback(info):
                self.matched[topic] = info.current_count
            return callback

        for topic, table in ((topics.TRUE_STATE, self.truth), (topics.REFERENCE, self.reference)):
            self.node.create_subscription(
                JointState, topic, store(topic, table), DATA_QOS, raw=True,
                event_callbacks=SubscriptionEventCallbacks(matched=on_matched(topic)))
        self.executor = make_executor(self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name='monitor', daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)

    def summary(self) -> dict:
        common = sorted(set(self.truth) & set(self.reference))
        errors = [self.truth[s] - self.reference[s] for s in common]
        rms = math.sqrt(sum(e * e for e in errors) / len(errors)) if errors else math.nan
        return {'tracking_rms': rms,
                'tracking_max': max((abs(e) for e in errors), default=math.nan),
                'tracking_samples': len(errors), 'received': dict(self.received),
                'missing_stamps': {topics.TRUE_STATE: _missing(self.truth, self.reference),
                                   topics.REFERENCE: _missing(self.reference, self.truth)}}


def _missing(table: Dict[int, float], other: Dict[int, float], show: int = 5) -> dict:
    """Stamps (s) the other topic has and this one lacks: how many, first and last few."""
    gone = sorted(set(other) - set(table))
    return {'count': len(gone), 'first': [g * 1e-9 for g in gone[:show]],
            'last': [g * 1e-9 for g in gone[-show:]]}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='rukf-closed-loop', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=60.0,
                        help='simulated seconds (default 60)')
    parser.add_argument('--real-time-factor', type=float, default=0.0,
                        help='<= 0: lock-step, as fast as the graph answers (default); 1.0: real time')
    parser.add_argument('--clock', choices=('sim', 'wall'), default='sim',
                        help='sim: motor_sim drives /clock and every node uses simulated time '
                             '(default); wall: stamps from the system clock, as with a live graph '
                             '(needs --real-time-factor 1)')
    parser.add_argument('--estimator', choices=('rukf', 'ukf'), default=None,
                        help='filter (default: config/rukf_estimator.yaml, rukf)')
    parser.add_argument('--horizon', type=int, default=None, help='RUKF horizon (default: config, 4)')
    parser.add_argument('--output', type=Path, default=None,
                        help='run folder (default runs/<timestamp>); the bag goes to <output>/bag')
    parser.add_argument('--no-record', action='store_true', help='do not start the recorder')
    parser.add_argument('--config-dir', type=Path, default=None,
                        help='folder with motor_sim.yaml, rukf_estimator.yaml, controller.yaml')
    parser.add_argument('--set', action='append', default=[], metavar='NODE.PARAM=VALUE',
                        help='override a node parameter (repeatable), e.g. controller.kp=50.0')
    parser.add_argument('--prefix', action='append', default=[], metavar='NODE=COMMAND',
                        help='start NODE through COMMAND (repeatable), e.g. motor_sim="taskset -c 1" or '
                             'motor_sim="ip netns exec host_a"')
    parser.add_argument('--startup-timeout', type=float, default=60.0,
                        help='wall seconds for the graph to come up (default 60)')
    parser.add_argument('--drain', type=float, default=1.0,
                        help='wall seconds between motor_sim ending and stopping the others')
    parser.add_argument('--quiet', action='store_true', help='no progress lines')
    return parser


def run(args) -> dict:
    """Run the loop; returns the summary dict (also written to ``<output>/summary.json``)."""
    if args.duration <= 0 or not math.isfinite(args.duration):
        raise SystemExit('rukf-closed-loop: --duration must be > 0 simulated seconds')
    if args.clock == 'wall' and args.real_time_factor != 1.0:
        raise SystemExit('rukf-closed-loop: --clock wall needs --real-time-factor 1.0 (stamps must '
                         'keep pace with the wall clock)')
    settings = parse_settings(args.set)
    prefixes = parse_prefixes(args.prefix)
    output = args.output or Path('runs') / time.strftime('%Y%m%d-%H%M%S')
    output.mkdir(parents=True, exist_ok=True)
    logs = output / 'logs'
    configs = args.config_dir or config_dir()
    record = not args.no_record and recorder_available()
    bag_dir = output / 'bag'
    sim_time = args.clock == 'sim'
    env = child_environment()
    env.setdefault('ROS_LOG_DIR', str((logs / 'ros').resolve()))

    def command(name: str, extra: Dict[str, object], params_files) -> List[str]:
        return prefixes.get(name, []) + node_command(name, params(name, extra), params_files=params_files)

    def params(name: str, extra: Dict[str, object]):
        merged = dict(extra)
        merged.update({k: _Raw(_as_declared(name, k, v)) for k, v in settings.get(name, {}).items()})
        return merged

    estimator_params: Dict[str, object] = {'use_sim_time': sim_time}
    if args.estimator:
        estimator_params['estimator'] = args.estimator
    if args.horizon is not None:
        estimator_params['horizon'] = args.horizon
    if args.real_time_factor > 0:
        # Paced runs: the estimator takes the latest command instead of waiting for the previous
        # sample's. Waiting chains estimator -> controller -> estimator into one round trip per
        # sample, which a loaded machine cannot hold at 1 kHz (the backlog then grows without bound).
        # Lock-step runs keep the wait: there it costs nothing and makes the run deterministic.
        estimator_params['torque_wait'] = 0.0
    wait_subs, wait_pubs = _expected_graph(record, sim_time)
    started = time.monotonic()
    processes: Dict[str, NodeProcess] = {}
    monitor = Monitor()
    interrupted = threading.Event()
    previous = {s: signal.signal(s, lambda *_: interrupted.set()) for s in (signal.SIGINT,
                                                                           signal.SIGTERM)}
    try:
        if record:
            recorder_config = [configs / 'recorder.yaml'] if (configs / 'recorder.yaml').is_file() else []
            processes['recorder'] = NodeProcess('recorder', command(
                'recorder', {'output': str(bag_dir.resolve()), 'use_sim_time': sim_time}, recorder_config), logs, env)
        for name, extra in (('rukf_estimator', estimator_params),
                            ('controller', {'use_sim_time': sim_time})):
            processes[name] = NodeProcess(name, command(name, extra, [configs / f'{name}.yaml']), logs, env)
        deadline = time.monotonic() + args.startup_timeout
        while monitor.matched[topics.REFERENCE] < 1 and time.monotonic() < deadline:
            if any(not p.running() for p in processes.values()) or interrupted.is_set():
                break
            time.sleep(0.02)
        sim_params = {'real_time_factor': args.real_time_factor, 'duration': args.duration,
                      # Lock-step: a healthy graph always answers; on a loaded machine it may take
                      # long. A dead node is noticed by the runner, not by this timeout.
                      'command_timeout': LOCK_STEP_COMMAND_TIMEOUT,
                      'publish_clock': sim_time, 'wait_for_subscribers': wait_subs,
                      'wait_for_publishers': wait_pubs, 'startup_timeout': args.startup_timeout}
        processes['motor_sim'] = NodeProcess('motor_sim', command('motor_sim', sim_params,
                                                                  [configs / 'motor_sim.yaml']), logs, env)
        if not args.quiet:
            print(f'rukf-closed-loop: {", ".join(processes)} started; {args.duration:g} s of '
                  f'simulated time, ' + ('lock-step' if args.real_time_factor <= 0 else
                                         f'real-time factor {args.real_time_factor:g}'), flush=True)
        sim = processes['motor_sim']
        next_progress = time.monotonic() + 10.0
        while sim.running() and not interrupted.is_set():
            dead = [p.name for p in processes.values() if not p.running() and p is not sim]
            if dead:
                print(f'rukf-closed-loop: {", ".join(dead)} exited early; stopping', flush=True)
                for name in dead:
                    tail = processes[name].stderr_text().strip().splitlines()[-3:]
                    print('\n'.join(f'  {name}: {line}' for line in tail), flush=True)
                break
            if not args.quiet and time.monotonic() > next_progress:
                print(f'  simulated {monitor.latest_stamp * 1e-9:7.1f} s of {args.duration:g} s',
                      flush=True)
                next_progress += 10.0
            time.sleep(0.1)
        exit_codes = {'motor_sim': sim.stop()}
        time.sleep(args.drain)
        for name in ('rukf_estimator', 'controller', 'recorder'):
            if name in processes:
                exit_codes[name] = processes[name].stop()
    finally:
        for p in processes.values():
            if p.running():
                p.stop(timeout=2.0)
        monitor.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    wall = time.monotonic() - started
    for name, code in exit_codes.items():
        if code:
            tail = processes[name].stderr_text().strip().splitlines()[-3:]
            print(f'rukf-closed-loop: {name} exited with {code}:', flush=True)
            print('\n'.join(f'  {line}' for line in tail), flush=True)
    stats = {name: p.stats for name, p in processes.items()}
    summary = summarise(stats, monitor.summary(), exit_codes, wall, output, bag_dir if record else None)
    summary['cpu_seconds'] = {name: p.cpu_seconds for name, p in processes.items()}
    summary['interrupted'] = interrupted.is_set()
    summary['config_dir'] = str(configs)
    (output / 'summary.json').write_text(json.dumps(summary, indent=2, default=str) + '\n')
    return summary


def summarise(stats: Dict[str, Optional[dict]], monitor: dict, exit_codes: Dict[str, int],
              wall: float, output: Path, bag_dir: Optional[Path]) -> dict:
    """Message accounting and figures from the nodes' stats lines and the monitor."""
    publisher_of = {}
    for name, s in stats.items():
        for topic, n in (s or {}).get('published', {}).items():
            publisher_of[topic] = (name, n)
    receivers = {name: (s or {}).get('received', {}) for name, s in stats.items()}
    receivers[MONITOR] = monitor['received']
    messages = []
    for topic in COUNTED:
        source, published = publisher_of.get(topic, (None, 0))
        for name, received in receivers.items():
            if topic in received or (name == 'recorder' and stats.get('recorder')):
                got = received.get(topic, 0)
                # Counted commands answer an estimate; the controller's watchdog commands are
                # counted apart (its stats' watchdog_commands), so a subscriber may get more.
                messages.append({'topic': topic, 'publisher': source, 'published': published,
                                 'subscriber': name, 'received': got, 'lost': max(0, published - got)})
    sim = stats.get('motor_sim') or {}
    truth = (sim.get('truth') or {}).get('alpha')
    estimator = stats.get('rukf_estimator') or {}
    final = estimator.get('final') or {}
    return {
        'sample_rate_achieved': sim.get('samples', 0) / sim['wall_time'] if sim.get('wall_time')
        else None,
        'estimator_latency': estimator.get('latency') or {},
        'samples_missed_by_estimator': estimator.get('samples_missed'),
        'duration_sim': sim.get('sim_time'),
        'wall_time': wall,
        'real_time_factor_achieved': (sim.get('sim_time') or 0.0) / sim['wall_time']
        if sim.get('wall_time') else None,
        'late_commands': sim.get('late_commands'),
        'watchdog_commands': (stats.get('controller') or {}).get('watchdog_commands'),
        'tracking_rms': monitor['tracking_rms'],
        'tracking_max': monitor['tracking_max'],
        'tracking_samples': monitor['tracking_samples'],
        'monitor_missing': monitor.get('missing_stamps'),
        'alpha_true': truth,
        'alpha_initial': final.get('alpha_first'),
        'alpha_final': final.get('alpha'),
        'alpha_final_std': final.get('alpha_std'),
        'messages': messages,
        'lost_total': sum(max(0, m['lost']) for m in messages),
        'dropped': {name: (s or {}).get('dropped', {}) for name, s in stats.items()},
        'exit_codes': exit_codes,
        'missing_stats': sorted(name for name, s in stats.items() if s is None),
        'output': str(output),
        'recording': str(bag_dir) if bag_dir is not None else None,
    }


def _fmt(values, digits=4):
    return '[' + ', '.join(f'{v:.{digits}g}' for v in values) + ']' if values else 'n/a'


def print_summary(s: dict, out=None) -> None:
    out = out or sys.stdout
    p = lambda *a: print(*a, file=out)  # noqa: E731
    rtf = s['real_time_factor_achieved']
    p(f'\nsimulated {s["duration_sim"] or 0:.3f} s in {s["wall_time"]:.1f} s wall'
      + (f' (real-time factor {rtf:.2f})' if rtf else ''))
    latency = s.get('estimator_latency') or {}
    if latency:
        p(f'estimator latency (encoder stamp -> estimate published, node clock): '
          f'p50 {latency["p50"] * 1e3:.3f} ms, p99 {latency["p99"] * 1e3:.3f} ms, '
          f'max {latency["max"] * 1e3:.3f} ms')
    p(f'tracking RMS (theta - theta_r): {s["tracking_rms"]:.5f} rad   max {s["tracking_max"]:.5f} rad')
    if s['alpha_final']:
        std = s['alpha_final_std'] or [math.nan] * 3
        pairs = ', '.join(f'{a:.4g} ± {d:.2g}' for a, d in zip(s['alpha_final'], std))
        p(f'alpha_hat final: [{pairs}]   truth {_fmt(s["alpha_true"])}   initial '
          f'{_fmt(s["alpha_initial"])}')
    p('messages (published -> received by each subscriber):')
    p(f'  {"topic":28s} {"publisher":15s} {"published":>9s}  {"subscriber":20s} {"received":>9s} {"lost":>5s}')
    for m in s['messages']:
        p(f'  {m["topic"]:28s} {str(m["publisher"]):15s} {m["published"]:9d}  '
          f'{m["subscriber"]:20s} {m["received"]:9d} {m["lost"]:5d}')
    p(f'lost messages: {s["lost_total"]}   late torque commands: {s["late_commands"]}   '
      f'watchdog torque commands (not counted above): {s.get("watchdog_commands")}')
    dropped = {n: d for n, d in s['dropped'].items() if d}
    if dropped:
        p(f'dropped (bad input): {json.dumps(dropped)}')
    samples = round((s['duration_sim'] or 0) * 1000)
    cpu = {n: c for n, c in (s.get('cpu_seconds') or {}).items() if c is not None}
    if cpu and samples:
        p('CPU per 1 ms sample: ' + ', '.join(f'{n} {c / samples * 1e3:.3f} ms' for n, c in cpu.items()))
    p('exit codes: ' + ', '.join(f'{n} {c}' for n, c in s['exit_codes'].items()))
    if s['missing_stats']:
        p(f'no RUKF_STATS line from: {", ".join(s["missing_stats"])}')
    p(f'recording: {s["recording"] or "none (recorder not started)"}')
    p(f'run folder: {s["output"]} (summary.json, logs/)')


def succeeded(summary: dict) -> bool:
    return (all(code == 0 for code in summary['exit_codes'].values()) and summary['lost_total'] == 0
            and not summary['missing_stats'] and not summary['interrupted'])


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    summary = run(args)
    print_summary(summary)
    return 0 if succeeded(summary) else 1


if __name__ == '__main__':
    sys.exit(main())
