"""What every rukf_ros node process shares: the node base class and the ``main`` around it.

:func:`run_node` initialises rclpy on a context of its own, builds the node, logs its start-up
line, spins until SIGINT/SIGTERM (or until the node says it is done), then prints the node's
``RUKF_STATS`` line and shuts down cleanly with exit code 0. Bad arguments end the process with exit
code 2 and one line on stderr naming what was wrong: an invalid or unknown parameter (rclpy's own
``use_sim_time`` too), and anything
rcl cannot parse (a missing or malformed ``--params-file``, ``-p horizon:=[1,``, a mixed-type array).
Signals are handled here rather than by rclpy's handler so that the node is
still alive to report its statistics.
"""
import os
import re
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from rukf_ros.estimation.blas_threads import limit_blas_threads
from rukf_ros.nodes import lifeline
from rukf_ros.nodes.parameters import ParameterError
from rukf_ros.nodes.shared_clock import USE_SIM_TIME, plan_clock
from rukf_ros.nodes.stats import MessageCounters, format_stats_line

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_PARAMETER = 2

#: How long a closing process waits, all its nodes together, for their subscribers to acknowledge what they
#: published (s): a recorder behind a lock-step loop by up to the writers' history (10000 samples, 10 s at 1 kHz)
#: must catch up before the writers go, or what it had not received yet is lost with them (with 2 s per
#: publisher, one 3 s --compose all run at load 10 lost 781 messages to the recorder process).
FLUSH_TIMEOUT = 15.0

#: Longest a spin waits before looking at the stop flag again (s): bounds the reaction to a signal.
SPIN_PERIOD = 0.05

#: How long composed nodes keep spinning once their loop has ended (s): what one of them published to
#: another just before (a signal between an estimate and the controller taking it) is still delivered.
DELIVERY_TIME = 0.1


class GraphNode(Node):
    """Base of the rukf_ros nodes: message counters, the stats line, a stop flag, ``run``."""

    #: Spin this node with rclpy's EventsExecutor (see :func:`make_executor`).
    EVENTS_EXECUTOR = False
    #: This node's ``run`` drives the process (motor_sim's sample loop): composed with others, it spins the
    #: shared executor for all of them.
    DRIVES_LOOP = False

    def __init__(self, name: str, *, context=None, parameter_overrides=None, cli_args=None):
        try:
            super().__init__(name, context=context, parameter_overrides=parameter_overrides,
                             cli_args=cli_args)
        except ParameterException as exc:   # rclpy's own parameters (use_sim_time:=maybe), declared here
            raise ParameterError(_rclpy_parameter_reason(exc)) from None
        self.counters = MessageCounters()
        self.exit_code = EXIT_OK
        self.done = False  # set by a node that has finished its job (motor_sim after `duration`)

    def stats(self) -> dict:
        """The ``RUKF_STATS`` payload; nodes add their own keys."""
        return self.counters.as_dict(self.get_name())

    def stamps_sim_time(self) -> bool | None:
        """A node whose stamps are its process's time (motor_sim): whether they are simulated time; else None.
        Composed nodes run on that clock (shared_clock)."""
        return None

    def run(self, executor: Executor, stop: threading.Event) -> None:
        """Process callbacks until ``stop`` is set or the node is done."""
        while not stop.is_set() and not self.done and self.context.ok():
            executor.spin_once(timeout_sec=SPIN_PERIOD)


def _rclpy_parameter_reason(exc: ParameterException) -> str:
    """rclpy's refusal of one of its own parameters as our one line: ``invalid parameter 'use_sim_time':
    expected a bool, got 'maybe'``."""
    text = ' '.join(str(exc).split())
    typed = re.match(r"Trying to set parameter '([^']*)' to '(.*)' of type '\w+', expecting type '(\w+)'", text)
    if typed:
        name, value, expected = typed.groups()
        return f"invalid parameter '{name}': expected a {expected.lower()}, got '{value}'"
    return f'invalid parameter: {text}'


def flush_publishers(node: Node, deadline: float) -> None:
    """Wait (until ``deadline`` on the monotonic clock) until reliable subscribers have acknowledged everything
    published, so that the last samples are not lost when the process exits right after sending them."""
    for publisher in list(node.publishers):
        try:
            publisher.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic())))
        except Exception:  # a destroyed or invalid publisher has nothing left to flush
            pass


def make_executor(context, events: bool = True) -> Executor:
    """The executor a node process spins.

    ``events``: rclpy's EventsExecutor (callbacks dispatched from C++; measured in one process,
    rclpy 7.1: a raw subscription's take + callback 2.5 us against 81 us with the
    SingleThreadedExecutor, a typed one 22 us against 107 us); a node opts in with
    ``GraphNode.EVENTS_EXECUTOR``. ``RUKF_EXECUTOR=single_threaded`` forces rclpy's
    SingleThreadedExecutor everywhere.
    """
    if not events or os.environ.get('RUKF_EXECUTOR') == 'single_threaded':
        return SingleThreadedExecutor(context=context)
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


class ArgumentError(ValueError):
    """Command-line arguments rcl could not parse; the message is one line."""


def _rcl_reason(exc: BaseException) -> str:
    """rcl's error text on one line, without its source locations (``, at /.../parse.c:935``)."""
    text = ' '.join(str(exc).split())
    text = re.sub(r',? at \S+:\d+', '', text)
    return re.sub(r'^failed to initialize rcl: ', '', text).rstrip('. ')


def init_context(argv: Sequence[str], context) -> None:
    """``rclpy.init`` on ``context``; arguments rcl cannot parse raise :class:`ArgumentError`.

    rcl logs its own "Failed to parse global arguments" to stderr before failing; stderr (the file
    descriptor, as rcl writes it) is held back during the call and passed on only if it succeeds,
    so a failure is one line.
    """
    saved = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        failure = None
        try:
            rclpy.init(args=list(argv), context=context, signal_handler_options=SignalHandlerOptions.NO)
        except RuntimeError as exc:   # rclpy's RCLError
            failure = exc
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
        if failure is not None:
            raise ArgumentError(f'invalid arguments: {_rcl_reason(failure)}') from None
        held.seek(0)
        output = held.read()
        if output:
            os.write(2, output)


def run_node(node_class: Callable[..., GraphNode], args: Sequence[str] | None = None) -> int:
    """Run one node process; returns its exit code."""
    return run_nodes([node_class], args)


def run_nodes(node_classes: Sequence[Callable[..., GraphNode]], args: Sequence[str] | None = None,
              own_thread: Sequence[Callable[..., GraphNode]] = (), wire=None) -> int:
    """Run several nodes in one process (composition): one context, and one executor for all of them, so
    their messages to each other stay inside the process; returns the worst exit code.

    ``own_thread``: node classes that keep their own spin loop (the recorder's batch taking sleeps
    between takes, which would stall the others) and run it in a thread of their own, on the same context.
    Each node reads its own section of a ``--params-file`` and ``-p <node>:<name>:=<value>`` arguments.
    ``wire(nodes, executor) -> executor``: links the shared nodes in the process before they spin and returns
    the executor their loop spins (rukf_ros.nodes.fused_loop).
    All run on one clock: motor_sim's if it is one of them, else the ``use_sim_time`` given (shared_clock); a
    ``use_sim_time`` contradicting it is refused in one line. Each prints its own ``RUKF_STATS`` line on shutdown.
    """
    argv: list[str] = list(sys.argv if args is None else args)
    classes = list(node_classes) + list(own_thread)
    name = '+'.join(getattr(c, 'NODE_NAME', c.__name__) for c in classes)
    # Small matrices at 1 kHz: BLAS worker threads only add wake-up latency (see blas_threads).
    limit_blas_threads(1)
    context = rclpy.Context()
    try:
        init_context(argv, context)
    except ArgumentError as exc:
        print(f'{name}: {exc}', file=sys.stderr, flush=True)
        return EXIT_BAD_PARAMETER
    stop = threading.Event()
    lifeline.watch(stop.set)     # stop, as on SIGINT, when the process that started this one dies

    def request_stop(signum, frame):
        stop.set()

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    nodes: list[GraphNode] = []
    executors: list[Executor] = []
    threads: list[threading.Thread] = []
    try:
        built = _build_on_one_clock(classes, context, name)
        if built is None:
            return EXIT_BAD_PARAMETER
        nodes.extend(built)
        for node in nodes:
            summary = getattr(node, 'startup_summary', None)
            if summary is not None:
                node.get_logger().info(summary())
        shared, separate = nodes[:len(node_classes)], nodes[len(node_classes):]
        executor = make_executor(context, events=all(getattr(n, 'EVENTS_EXECUTOR', False) for n in shared))
        executors.append(executor)
        for node in shared:
            executor.add_node(node)
        if wire is not None:
            executor = wire(shared, executor)
        for node in separate:
            own = make_executor(context, events=getattr(node, 'EVENTS_EXECUTOR', False))
            own.add_node(node)
            executors.append(own)
            threads.append(threading.Thread(target=node.run, args=(own, stop), name=node.get_name(), daemon=True))
            threads[-1].start()
        _spin(shared, executor, stop)
        if len(shared) > 1:
            _deliver_pending(executor)
        stop.set()
        for thread in threads:
            thread.join(timeout=10.0)
        return max(node.exit_code for node in nodes)
    finally:
        stop.set()
        flush_deadline = time.monotonic() + FLUSH_TIMEOUT
        for node in nodes:
            flush_publishers(node, flush_deadline)
            print(format_stats_line(node.stats()), flush=True)
        for executor in executors:
            executor.shutdown(timeout_sec=1.0)
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _build(node_class, context, overrides=None) -> GraphNode | None:
    """``node_class`` on ``context``, or None after its one-line refusal on stderr."""
    try:
        return node_class(context=context, parameter_overrides=overrides)
    except ParameterError as exc:
        print(f'{getattr(node_class, "NODE_NAME", node_class.__name__)}: {exc}', file=sys.stderr, flush=True)
        return None


def _given_use_sim_time(node: Node) -> bool | None:
    """``use_sim_time`` as the command line or a parameter file gave it to ``node`` (None: not given)."""
    given = node._parameter_overrides.get(USE_SIM_TIME)   # rclpy's record of exactly that, per node
    return given.value if given is not None and isinstance(given.value, bool) else None


def _probe_use_sim_time(node_name: str, context) -> bool | None:
    """What ``use_sim_time`` the node called ``node_name`` is given, read before it is built (a bare node of
    that name reads the same arguments; the real one is then built with the clock it must have)."""
    try:
        probe = Node(node_name, context=context, start_parameter_services=False, enable_rosout=False)
    except Exception:   # a malformed value: the real node refuses it in its own words
        return None
    try:
        return _given_use_sim_time(probe)
    finally:
        probe.destroy_node()


def _build_on_one_clock(classes, context, process_name: str) -> list[GraphNode] | None:
    """Build ``classes`` (in that order) so that they all run on one clock (shared_clock): the node that drives
    the loop first, then the others with the ``use_sim_time`` its stamps need. None after a one-line refusal."""
    if len(classes) == 1:
        node = _build(classes[0], context)
        return None if node is None else [node]
    order = sorted(range(len(classes)), key=lambda i: not getattr(classes[i], 'DRIVES_LOOP', False))
    nodes: dict = {}
    driver = None
    if getattr(classes[order[0]], 'DRIVES_LOOP', False):
        nodes[order[0]] = _build(classes[order[0]], context)
        if nodes[order[0]] is None:
            return None
        lead = nodes[order[0]]
        if lead.stamps_sim_time() is not None:
            driver = (lead.get_name(), lead.stamps_sim_time(), _given_use_sim_time(lead))
        order = order[1:]
    names = {i: getattr(classes[i], 'NODE_NAME', classes[i].__name__) for i in order}
    plan, reason = plan_clock(driver, {names[i]: _probe_use_sim_time(names[i], context) for i in order})
    if reason:
        print(f'{process_name}: {reason}', file=sys.stderr, flush=True)
        for node in nodes.values():
            node.destroy_node()
        return None
    for i in order:
        told = [Parameter(USE_SIM_TIME, value=plan[names[i]])] if names[i] in plan else None
        nodes[i] = _build(classes[i], context, told)
        if nodes[i] is None:
            for node in nodes.values():
                if node is not None:
                    node.destroy_node()
            return None
    return [nodes[i] for i in range(len(classes))]


def _deliver_pending(executor: Executor) -> None:
    """Spin ``executor`` for DELIVERY_TIME: messages already inside the process reach their callbacks (the
    executor cannot say when its queue is empty, so the time is bounded instead)."""
    end = time.monotonic() + DELIVERY_TIME
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=max(0.0, end - time.monotonic()))


def _spin(nodes: Sequence[GraphNode], executor: Executor, stop: threading.Event) -> None:
    """One node, or a group with a node that drives the loop (``DRIVES_LOOP``, motor_sim): that node's ``run``
    (motor_sim's sample loop spins the shared executor); else spin them together until a signal, or until
    one of them is done.

    ``RUKF_PROFILE=<dir>``: profile the spinning thread with cProfile into ``<dir>/<node names>.prof``
    (benchmarks/node_cost.py); ``RUKF_PROFILE_TIMER=cpu``: in CPU time of that thread instead of wall time.
    """
    profile_dir = os.environ.get('RUKF_PROFILE')
    if not profile_dir:
        _spin_nodes(nodes, executor, stop)
        return
    import cProfile
    timer = time.thread_time if os.environ.get('RUKF_PROFILE_TIMER') == 'cpu' else None
    with (cProfile.Profile(timer) if timer else cProfile.Profile()) as profile:
        _spin_nodes(nodes, executor, stop)
    profile.dump_stats(os.path.join(profile_dir, '+'.join(node.get_name() for node in nodes) + '.prof'))


def _spin_nodes(nodes: Sequence[GraphNode], executor: Executor, stop: threading.Event) -> None:
    driver = next((node for node in nodes if node.DRIVES_LOOP), None)
    if len(nodes) == 1 or driver is not None:
        (driver or nodes[0]).run(executor, stop)
        return
    while not stop.is_set() and not any(node.done for node in nodes) and nodes[0].context.ok():
        executor.spin_once(timeout_sec=SPIN_PERIOD)
