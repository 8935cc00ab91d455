"""An estimator fed faster than it can estimate stays responsive: it answers parameter requests and keeps its
/diagnostics period, sheds its backlog on purpose (counted), logs one WARN while behind and one INFO once caught
up. The node runs as a process of its own (run_node, the EventsExecutor, as installed); it is made slower than
its input by a test-only subclass that sleeps in every filter step, so it is behind whatever the machine's speed
(a loaded machine only makes it slower). The time bounds are generous liveness bounds, not speed asserts."""
import sys
import threading
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import GetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from ros_helpers import TIMEOUT, diagnostic_values
from sensor_msgs.msg import JointState

from rukf_ros.cdr import JointStateWriter
from rukf_ros.nodes import topics
from rukf_ros.nodes.qos import DATA_QOS, DIAGNOSTICS_QOS
from rukf_ros.runner.processes import NodeProcess, child_environment

#: Each filter step of the test's estimator sleeps this long (s): at most 500 samples a second.
STEP_SLEEP = 0.002
#: The encoder stream: 5 kHz, sent in bursts of 50 every 10 ms, stamped on the wall clock (the node clock).
RATE = 5000.0
BURST = 50
FEED_SECONDS = 5.0
DIAGNOSTICS_PERIOD = 0.5
#: Liveness bound on a parameter request. A deaf node never answers (the defect: 30 s timeouts); beside two CPU
#: hogs a starved node still answers, in up to 1-2 s. The issue's 1 s target on a quiet machine is a measured
#: figure (docs/launch.md), not an assert: a timing assert would fail on a busy machine.
ANSWER_WITHIN = 10.0

SLOW_ESTIMATOR = f'''
import sys, time
from rukf_ros.nodes.controller import ControllerNode
from rukf_ros.nodes.rukf_estimator import EstimatorNode
from rukf_ros.nodes.runtime import run_nodes

class SlowEstimator(EstimatorNode):
    def _process(self, *args, **kwargs):
        time.sleep({STEP_SLEEP})
        return super()._process(*args, **kwargs)

sys.exit(run_nodes([SlowEstimator] + ([ControllerNode] if sys.argv[1] == 'container' else []), sys.argv))
'''


def _feed(context, stop: threading.Event, sent: list) -> None:
    """Publish the encoder stream (angle and applied effort: no torque topic needed) until ``stop``."""
    node = Node('fast_encoder', context=context)
    publisher = node.create_publisher(JointState, topics.ENCODER, DATA_QOS)
    writer = JointStateWriter(['motor_joint'], (1, 0, 1))
    while publisher.get_subscription_count() < 1 and not stop.is_set():
        time.sleep(0.01)
    start = time.time_ns()
    k = 0
    try:
        while not stop.is_set():
            due = start + int(k * 1e9 / RATE)      # stamps on the wall clock, 5 kHz
            for _ in range(BURST):
                stamp = start + int(k * 1e9 / RATE)
                publisher.publish(writer.encode(stamp, 1e-4 * k, 0.05))
                k += 1
            sent[0] = k
            time.sleep(max(0.0, (due + int(BURST * 1e9 / RATE) - time.time_ns()) * 1e-9))
    finally:
        node.destroy_node()


@pytest.mark.parametrize('layout, asked', [('node', 'rukf_estimator'), ('container', 'controller')])
def test_an_estimator_fed_faster_than_it_estimates_stays_responsive_and_sheds(tmp_path, layout, asked):
    # container: estimation_container's layout (estimator and controller on one executor): the controller
    # is asked, and must not go deaf behind the estimator's backlog either.
    argv = [sys.executable, '-c', SLOW_ESTIMATOR, layout, '--ros-args',
            '-p', f'diagnostics_period:={DIAGNOSTICS_PERIOD}']
    estimator = NodeProcess('rukf_estimator', argv, tmp_path, child_environment())
    feeder_context, context = rclpy.Context(), rclpy.Context()
    rclpy.init(context=feeder_context, signal_handler_options=SignalHandlerOptions.NO)
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    client_node = Node('deaf_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(client_node)
    diagnostics = {'rukf_estimator': [], asked: []}     # per node: (monotonic arrival, values)

    def on_diagnostics(array):
        for name, received in diagnostics.items():
            values = diagnostic_values(array, name)
            if values is not None:
                received.append((time.monotonic(), values))

    client_node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, DIAGNOSTICS_QOS)
    client = client_node.create_client(GetParameters, f'/{asked}/get_parameters')
    stop, sent = threading.Event(), [0]
    feeder = threading.Thread(target=_feed, args=(feeder_context, stop, sent), daemon=True)

    def spin_until(predicate, timeout):
        end = time.monotonic() + timeout
        while not predicate() and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        return predicate()

    def ask() -> float:
        """Seconds until get_parameters(diagnostics_period) is answered (inf: not within ANSWER_WITHIN)."""
        sent_at = time.monotonic()
        future = client.call_async(GetParameters.Request(names=['diagnostics_period']))
        if not spin_until(future.done, ANSWER_WITHIN):
            client.remove_pending_request(future)
            return float('inf')
        assert future.result().values[0].double_value == DIAGNOSTICS_PERIOD
        return time.monotonic() - sent_at

    try:
        assert spin_until(lambda: client.service_is_ready() or not estimator.running(), TIMEOUT), \
            estimator.stderr_text()
        assert estimator.running(), estimator.stderr_text()
        feeder.start()
        assert spin_until(lambda: sent[0] > 0, TIMEOUT)
        fed_from = time.monotonic()
        answers = []
        while time.monotonic() - fed_from < FEED_SECONDS:
            answers.append(ask())
            spin_until(lambda: False, 0.3)
        fed_for = time.monotonic() - fed_from
        during = {name: [values for arrived, values in received if fed_from <= arrived]
                  for name, received in diagnostics.items()}
        stop.set()
        feeder.join(TIMEOUT)
        assert all(answer <= ANSWER_WITHIN for answer in answers), (answers, estimator.stderr_text()[-2000:])
        # /diagnostics kept coming while fed (at least one status per eight periods: a starved node is late, a
        # deaf one silent).
        for name, statuses in during.items():
            assert len(statuses) >= max(1, int(fed_for / (8 * DIAGNOSTICS_PERIOD))), (name, len(statuses), fed_for)
        print(f'get_parameters answered in {sorted(answers)} s')
        assert any(int(values['samples_shed']) > 0 for values in during['rukf_estimator'])
        # Fed no more, it catches up and says so.
        assert spin_until(lambda: 'caught up' in estimator.stderr_text() or not estimator.running(), TIMEOUT), \
            estimator.stderr_text()
    finally:
        stop.set()
        code = estimator.stop()
        executor.shutdown()
        client_node.destroy_node()
        rclpy.try_shutdown(context=context)
        rclpy.try_shutdown(context=feeder_context)
    assert code == 0, estimator.stderr_text()
    log = estimator.stderr_text()
    warn, info = log.find('behind:'), log.find('caught up')
    assert 0 <= warn < info, log
    assert log.count('behind:') == 1, log       # throttled: one WARN for one stretch behind
    stats = estimator.stats_by_node['rukf_estimator']
    print(f'answers {[f"{a:.3f}" for a in answers]} s; {len(during[asked])} diagnostics of {asked} in '
          f'{fed_for:.1f} s; stats received {stats["received"][topics.ENCODER]}, estimates {stats["estimates"]}, '
          f'shed {stats["samples_shed"]}')
    assert stats['samples_shed'] > 0
    # Every sample received is filtered, shed, dropped, or (one at most) held.
    assert stats['received'][topics.ENCODER] >= stats['samples_shed'] + stats['estimates']
