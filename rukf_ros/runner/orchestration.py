"""The closed loop's orchestration: which processes start in which order with which parameters, and how
they are stopped.

An in-process monitor (:mod:`rukf_ros.runner.monitor`), the recorder (unless ``--no-record``),
rukf_estimator and controller start first; once the monitor is matched to the controller, motor_sim
starts and itself waits until every expected subscriber is matched to its writers and the graph shows
the other expected endpoints (:func:`expected_graph`), so no sample is lost to discovery. motor_sim
drives ``/clock`` and stops by itself after ``--duration`` simulated seconds; then the others get time to
drain and are stopped with SIGINT (recorder last). Each prints its ``RUKF_STATS`` line, which
:func:`rukf_ros.runner.summary.summarise` reads.
"""
import math
import shlex
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

from rukf_ros.nodes import topics
from rukf_ros.runner.monitor import Monitor
from rukf_ros.runner.processes import NodeProcess, child_environment, node_command
from rukf_ros.runner.summary import SummaryFile, stop_reason, summarise

EXIT_BAD_INPUT = 2


class RunnerError(SystemExit):
    """A bad argument, or an output or prefix the run cannot use, found before any node runs: ``main`` prints
    it as one line and exits with status 2 (a SystemExit, so a caller of :func:`run` that does not catch it
    still stops with that status)."""

    def __init__(self, message: str):
        super().__init__(message)
        self.code = EXIT_BAD_INPUT

NODES = ('rukf_estimator', 'controller', 'motor_sim')
#: The process that holds estimator, controller (and recorder) with --compose (rukf_ros.nodes.container).
CONTAINER = 'estimation_container'
#: The process that holds motor_sim, estimator and controller with --compose all: the whole sample loop.
LOOP_CONTAINER = 'closed_loop_container'
#: The process that holds motor_sim, estimator and controller with --compose fused: one loop, each sample handed
#: on by a direct call (rukf_ros.nodes.fused_loop), every topic still published for observers.
FUSED = 'fused_loop'
#: --compose: which nodes share a process; the recorder stays a process of its own with 'all' (it then has
#: the second core to itself, and a crash of the loop cannot take the bag with it).
COMPOSE_CHOICES = ('estimation', 'all', 'fused')
LOCK_STEP_COMMAND_TIMEOUT = 10.0   # wall s motor_sim waits for a torque command
#: Lock-step without a recorder: /clock with every 10th sample (100 Hz simulated). The estimator and
#: controller need coarse time only (the controller's watchdog ages, 50 ms and more); a recorder takes its
#: receive times from /clock and keeps every tick.
LOCK_STEP_CLOCK_DECIMATION = 10
#: What the runner's estimator takes its torque from: motor_sim reports the applied torque in the encoder
#: sample's effort, so the command topic is not needed (rukf_estimator does not subscribe it then).
TORQUE_SOURCE = 'effort'


#: --recorder: where the recorder runs with --compose all / fused: 'process' (its own) or 'loop' (a node of the
#: loop's process, on its own thread).
RECORDER_PLACES = ('process', 'loop')


def recorder_placement(compose: str | None, asked: str | None) -> str:
    """Where the recorder runs: as ``--recorder`` says, else in the loop's process with ``--compose fused`` and in a
    process of its own otherwise; only the layouts with the whole loop in one process can hold it there."""
    if asked is not None and asked not in RECORDER_PLACES:
        raise RunnerError(f'--recorder expects one of {", ".join(RECORDER_PLACES)}, got {asked!r}')
    if asked == 'loop' and compose not in ('all', 'fused'):
        raise RunnerError('--recorder loop needs --compose all or --compose fused (the loop in one process)')
    return asked or ('loop' if compose == 'fused' else 'process')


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


def configured_estimator(configs: Path | None = None):
    """``(estimator, horizon)`` of ``rukf_estimator.yaml`` in ``configs`` (default :func:`config_dir`): what a run
    uses unless told otherwise; FrictionEstimatorConfig's defaults where the file does not say."""
    import yaml

    from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig
    defaults = FrictionEstimatorConfig()
    try:
        document = yaml.safe_load(((configs or config_dir()) / 'rukf_estimator.yaml').read_text(encoding='utf-8'))
        params = document['rukf_estimator']['ros__parameters']
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        params = {}
    return params.get('estimator', defaults.estimator), params.get('horizon', defaults.horizon)


def parse_settings(items: list[str]) -> dict[str, dict[str, str]]:
    """``["controller.kp=50", ...]`` -> ``{"controller": {"kp": "50"}}`` (values stay ROS YAML)."""
    settings: dict[str, dict[str, str]] = {}
    for item in items:
        key, sep, value = item.partition('=')
        node, dot, name = key.partition('.')
        if not sep or not dot or node not in NODES + ('recorder',) or not name:
            raise RunnerError(f'--set expects <node>.<parameter>=<value> with node '
                             f'one of {", ".join(NODES + ("recorder",))}, got {item!r}')
        settings.setdefault(node, {})[name] = value
    return settings


def parse_prefixes(items: list[str]) -> dict[str, list[str]]:
    """``["motor_sim=ip netns exec host_a", ...]`` -> ``{"motor_sim": ["ip", "netns", "exec", "host_a"]}``.

    A prefix is put before a node's command line, as launch's ``prefix`` does: ``ip netns exec``,
    ``taskset -c 1``, ``nice -n 5`` or a debugger.
    """
    prefixes: dict[str, list[str]] = {}
    for item in items:
        node, sep, command = item.partition('=')
        words = shlex.split(command) if sep else []
        names = NODES + ('recorder', CONTAINER, LOOP_CONTAINER, FUSED)
        if node not in names or not words:
            raise RunnerError(f'--prefix expects <node>=<command> with node one of '
                             f'{", ".join(names)} and a command, got {item!r}')
        prefixes[node] = words
    return prefixes


def _declared_defaults(node: str) -> dict[str, object]:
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


def as_declared(node: str, name: str, value: str) -> str:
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


def expected_graph(record: bool, sim_time: bool, monitor: bool = True, torque_source: str = TORQUE_SOURCE,
                   fused: bool = False):
    """What motor_sim must see before its first sample: subscribers and publishers per topic
    (``monitor``: the runner's monitor listens too; the launch file has none; ``torque_source``: the
    estimator's, which subscribes the command topic unless it is ``effort``; ``fused``: the loop's nodes take
    each other's messages by direct calls (fused_loop), so only observers subscribe)."""
    rec = 1 if record else 0
    mon = 1 if monitor else 0
    loop = 0 if fused else 1
    subscribers = {
        topics.ENCODER: loop + rec,                  # estimator
        topics.TRUE_STATE: mon + rec,                # monitor
        topics.TORQUE_COMMAND: loop * (1 + int(torque_source != 'effort')) + rec,   # motor_sim (, estimator)
        topics.STATE_ESTIMATE: loop + rec,           # controller
        topics.FRICTION_PARAMETERS: loop + rec,      # controller
        topics.REFERENCE: mon + rec,                 # monitor
    }
    if sim_time:
        # The time sources of estimator and controller, and the recorder's two: its time source (which alone
        # would satisfy a count of one before the recording subscription exists) and the recording.
        subscribers[topics.CLOCK] = 2 * loop + 2 * rec
    publishers = {topics.TORQUE_COMMAND: 1, topics.STATE_ESTIMATE: 1,
                  topics.FRICTION_PARAMETERS: 1, topics.REFERENCE: 1}
    return ([f'{t}:{n}' for t, n in subscribers.items() if n],
            [f'{t}:{n}' for t, n in publishers.items()])


def node_parameters(*, record: bool, sim_time: bool, real_time_factor: float, duration: float,
                    startup_timeout: float, estimator: str | None = None, horizon: int | None = None,
                    bag_dir: str = '', monitor: bool = True,
                    torque_source: str = TORQUE_SOURCE, fused: bool = False) -> dict[str, dict[str, object]]:
    """Per node, in start order, the parameters set on top of its config file: the graph of the main job,
    shared by :func:`run` and launch/closed_loop.launch.py (which has no monitor)."""
    estimator_params: dict[str, object] = {'use_sim_time': sim_time, 'torque_source': torque_source}
    if estimator:
        estimator_params['estimator'] = estimator
    if horizon is not None:
        estimator_params['horizon'] = horizon
    if real_time_factor > 0:
        # Paced runs: the estimator takes the latest command instead of waiting for the previous
        # sample's. Waiting chains estimator -> controller -> estimator into one round trip per
        # sample, which a loaded machine cannot hold at 1 kHz (the backlog then grows without bound).
        # Lock-step runs keep the wait: there it costs nothing and makes the run deterministic.
        estimator_params['torque_wait'] = 0.0
    wait_subs, wait_pubs = expected_graph(record, sim_time, monitor, torque_source, fused)
    nodes: dict[str, dict[str, object]] = {}
    if record:
        nodes['recorder'] = {'output': str(bag_dir), 'use_sim_time': sim_time}
    nodes['rukf_estimator'] = estimator_params
    nodes['controller'] = {'use_sim_time': sim_time}
    nodes['motor_sim'] = {'real_time_factor': float(real_time_factor), 'duration': float(duration),
                          # Lock-step: a healthy graph always answers; on a loaded machine it may take
                          # long. A dead node is noticed by the runner, not by this timeout.
                          'command_timeout': LOCK_STEP_COMMAND_TIMEOUT,
                          'publish_clock': sim_time,
                          'clock_decimation': LOCK_STEP_CLOCK_DECIMATION if real_time_factor <= 0 and not record else 1,
                          'wait_for_subscribers': wait_subs,
                          'wait_for_publishers': wait_pubs, 'startup_timeout': float(startup_timeout)}
    return nodes


def run(args) -> dict:
    """Run the loop; returns the summary dict (also written to ``<output>/summary.json``)."""
    return ClosedLoopRun(args).execute()


def _compose_choice(args) -> str | None:
    compose = getattr(args, 'compose', None) or None
    if compose is True:         # a caller of run() from before --compose took a value
        compose = 'estimation'
    if compose not in (None,) + COMPOSE_CHOICES:
        raise RunnerError(f'--compose expects one of {", ".join(COMPOSE_CHOICES)}, got {compose!r}')
    return compose


class ClosedLoopRun:
    """One run of the loop: the options checked and the output made ready on construction (a
    :class:`RunnerError` before any node starts), then :meth:`execute`: start the graph, supervise it until
    motor_sim ends (or a node dies, or Ctrl-C), stop the rest in order and write the summary."""

    def __init__(self, args):
        if args.duration <= 0 or not math.isfinite(args.duration):
            raise RunnerError('--duration must be > 0 simulated seconds')
        if args.clock == 'wall' and args.real_time_factor != 1.0:
            raise RunnerError('--clock wall needs --real-time-factor 1.0 (stamps must '
                              'keep pace with the wall clock)')
        self.args = args
        self.compose = _compose_choice(args)
        self.record = not args.no_record
        # The recorder in the loop's process (a node of it, on its own thread), or in a process of its own.
        placement = recorder_placement(self.compose, getattr(args, 'recorder', None))
        self.recorder_in_loop = placement == 'loop' and self.record
        self.settings = parse_settings(args.set)
        self.prefixes = parse_prefixes(getattr(args, 'prefix', []))
        for node, words in self.prefixes.items():
            if shutil.which(words[0]) is None:
                raise RunnerError(f'--prefix {node}: {words[0]}: no such program')
        self.output = args.output or Path('runs') / time.strftime('%Y%m%d-%H%M%S')
        self.logs = self.output / 'logs'
        try:
            self.logs.mkdir(parents=True, exist_ok=True)
            # Room for the summary taken now: a disk that fills up during the run cannot stop it being written.
            self.summary_file = SummaryFile.reserve(self.output / 'summary.json')
        except OSError as exc:
            raise RunnerError(f'--output {self.output}: {exc.strerror or exc}') from None
        self.configs = args.config_dir or config_dir()
        self.bag_dir = self.output / 'bag'
        self.env = child_environment()
        self.env.setdefault('ROS_LOG_DIR', str((self.logs / 'ros').resolve()))
        self.graph = node_parameters(
            record=self.record, sim_time=args.clock == 'sim', real_time_factor=args.real_time_factor,
            duration=args.duration, startup_timeout=args.startup_timeout, estimator=args.estimator,
            horizon=args.horizon, bag_dir=str(self.bag_dir),
            torque_source=self.settings.get('rukf_estimator', {}).get('torque_source', TORQUE_SOURCE),
            fused=self.compose == 'fused')
        self.processes: dict[str, NodeProcess] = {}
        self.monitor: Monitor | None = None
        self.interrupted = threading.Event()
        self.exit_codes: dict[str, int] = {}
        self.dead: list[str] = []

    # -- the command line of each process ------------------------------------------------------------------
    def _params(self, name: str) -> dict[str, object]:
        merged = dict(self.graph[name])
        merged.update({k: _Raw(as_declared(name, k, v)) for k, v in self.settings.get(name, {}).items()})
        return merged

    def _command(self, name: str, params_files) -> list[str]:
        return self.prefixes.get(name, []) + node_command(name, self._params(name), params_files=params_files)

    def _container_command(self, container, members, params_files) -> list[str]:
        # One process, each node's parameters addressed to it (-p <node>:<name>:=<value>).
        targeted = {f'{name}:{key}': value for name in members for key, value in self._params(name).items()}
        return self.prefixes.get(container, []) + node_command(
            'fused_loop' if container == FUSED else 'container', targeted, params_files=params_files,
            program_args=['--record'] if 'recorder' in members else [],
            function='closed_loop_main' if container == LOOP_CONTAINER else 'main')

    def _start(self, name: str, argv: list[str]) -> NodeProcess:
        try:
            process = NodeProcess(name, argv, self.logs, self.env)
        except OSError as exc:     # the program (a --prefix) cannot be run, or its log cannot be created
            raise RunnerError(f'{name}: cannot start {argv[0]}: {exc.strerror or exc}') from None
        self.processes[name] = process
        return process

    # -- the run ---------------------------------------------------------------------------------------------
    def execute(self) -> dict:
        started = time.monotonic()
        self.monitor = Monitor()
        previous = {s: signal.signal(s, lambda *_: self.interrupted.set()) for s in (signal.SIGINT,
                                                                                    signal.SIGTERM)}
        try:
            sim = self._start_graph()
            self._supervise(sim)
            self._stop_in_order(sim)
        finally:
            for p in self.processes.values():
                if p.running():
                    p.stop(timeout=2.0)
            self.monitor.close()
            for s, handler in previous.items():
                signal.signal(s, handler)
        return self._summary(time.monotonic() - started)

    def _start_graph(self) -> NodeProcess:
        """Start every process in order; motor_sim (or the process holding it) last. Returns that process."""
        compose, record, configs = self.compose, self.record, self.configs
        recorder_config = [configs / 'recorder.yaml'] if (configs / 'recorder.yaml').is_file() else []
        node_files = {name: [configs / f'{name}.yaml'] for name in NODES}
        if compose == 'estimation':
            members = ['rukf_estimator', 'controller'] + (['recorder'] if record else [])
            files = node_files['rukf_estimator'] + node_files['controller'] + (recorder_config if record else [])
            self._start(CONTAINER, self._container_command(CONTAINER, members, files))
        else:
            if record and not self.recorder_in_loop:
                self._start('recorder', self._command('recorder', recorder_config))
            if compose is None:
                for name in ('rukf_estimator', 'controller'):
                    self._start(name, self._command(name, node_files[name]))
        if compose in ('all', 'fused'):
            # motor_sim waits, inside the container, for every expected subscriber (the recorder's and the
            # monitor's included), so nothing here needs to wait first.
            loop_process = FUSED if compose == 'fused' else LOOP_CONTAINER
            members = ['motor_sim', 'rukf_estimator', 'controller'] + (['recorder'] if self.recorder_in_loop else [])
            files = [path for name in members[:3] for path in node_files[name]] + (
                recorder_config if self.recorder_in_loop else [])
            sim = self._start(loop_process, self._container_command(loop_process, members, files))
        else:
            deadline = time.monotonic() + self.args.startup_timeout
            while self.monitor.matched[topics.REFERENCE] < 1 and time.monotonic() < deadline:
                if any(not p.running() for p in self.processes.values()) or self.interrupted.is_set():
                    break
                time.sleep(0.02)
            sim = self._start('motor_sim', self._command('motor_sim', node_files['motor_sim']))
        args = self.args
        if not args.quiet:
            print(f'rukf-closed-loop: {", ".join(self.processes)} started; {args.duration:g} s of '
                  f'simulated time, ' + ('lock-step' if args.real_time_factor <= 0 else
                                         f'real-time factor {args.real_time_factor:g}'), flush=True)
        return sim

    def _supervise(self, sim: NodeProcess) -> None:
        """Until motor_sim ends: progress every 10 s; stop early when another process dies or on Ctrl-C."""
        args = self.args
        next_progress = time.monotonic() + 10.0
        while sim.running() and not self.interrupted.is_set():
            self.dead = [p.name for p in self.processes.values() if not p.running() and p is not sim]
            if self.dead:
                print(f'rukf-closed-loop: {", ".join(self.dead)} exited early; stopping', flush=True)
                for name in self.dead:
                    tail = self.processes[name].stderr_text().strip().splitlines()[-3:]
                    print('\n'.join(f'  {name}: {line}' for line in tail), flush=True)
                break
            if not args.quiet and time.monotonic() > next_progress:
                print(f'  simulated {self.monitor.elapsed():7.1f} s of {args.duration:g} s',
                      flush=True)
                next_progress += 10.0
            time.sleep(0.1)

    def _stop_in_order(self, sim: NodeProcess) -> None:
        """motor_sim first; after the drain time the others, the recorder last (it records what they flush)."""
        self.exit_codes = {sim.name: sim.stop()}
        time.sleep(self.args.drain)
        for name in ('rukf_estimator', 'controller', CONTAINER, 'recorder'):
            if name in self.processes:
                self.exit_codes[name] = self.processes[name].stop()

    def _summary(self, wall: float) -> dict:
        processes = self.processes
        for name, code in self.exit_codes.items():
            if code:
                tail = processes[name].stderr_text().strip().splitlines()[-3:]
                print(f'rukf-closed-loop: {name} exited with {code}:', flush=True)
                print('\n'.join(f'  {line}' for line in tail), flush=True)
        expected_nodes = ['motor_sim', 'rukf_estimator', 'controller'] + (['recorder'] if self.record else [])
        stats = {name: None for name in expected_nodes}
        for process in processes.values():
            stats.update(process.stats_by_node)
        summary = summarise(stats, self.monitor.summary(), self.exit_codes, wall, self.output,
                            self.bag_dir if self.record else None)
        summary['cpu_seconds'] = {name: p.cpu_seconds for name, p in processes.items()}
        summary['interrupted'] = self.interrupted.is_set()
        summary['config_dir'] = str(self.configs)
        summary['stopped_because'] = stop_reason(self.dead, self.exit_codes,
                                                 {n: p.stats_by_node for n, p in processes.items()},
                                                 {n: p.stderr_tail() for n, p in processes.items()})
        summary['log_errors'] = {p.name: p.log_error for p in processes.values() if p.log_error}
        problem = self.summary_file.write(summary)
        if problem:
            print(f'rukf-closed-loop: {self.output / "summary.json"}: not written: {problem}', file=sys.stderr,
                  flush=True)
        return summary
