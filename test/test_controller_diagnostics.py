"""The controller's /diagnostics say what it does with the estimate stream (issue 22 item 7): stale on arrival,
all refused, duplicated by a second estimator, and a silent estimator are each their own message and level --
before, it said "no estimate yet" while refusing every estimate as stale, "tracking" with the estimator killed
15.6 s earlier, and "tracking" while dropping duplicates from two publishers."""
import pytest
from node_driver import estimate_bytes, friction_bytes, set_clock
from ros_helpers import overrides

from rukf_ros.nodes import diagnostics
from rukf_ros.nodes.controller import SILENT_AFTER, ControllerNode

BASE = 5_000_000_000
STEP = 1_000_000


@pytest.fixture
def controller_factory(ros_context):
    """``make(**params)``: a controller on simulated time that waits for no alpha (``params`` override),
    destroyed after the test."""
    made = []

    def make(**params):
        values = dict(use_sim_time=True, alpha_wait=0.0)
        values.update(params)
        made.append(ControllerNode(context=ros_context, parameter_overrides=overrides(**values)))
        return made[-1]

    yield make
    for node in made:
        node.destroy_node()


def _feed(node, count, start=0, theta=0.0, twice=False, clock=True):
    for k in range(start, start + count):
        stamp = BASE + k * STEP
        if clock:
            set_clock(node, stamp)
        for _ in range(2 if twice else 1):
            node._on_friction(friction_bytes(stamp))
            node._on_estimate(estimate_bytes(stamp, theta, 0.0))


def test_fresh_estimates_are_tracking(controller_factory):
    node = controller_factory()
    assert node._report()[:2] == (diagnostics.WARN, 'no estimate yet on /rukf/state_estimate')
    _feed(node, 50)
    assert node._report()[:2] == (diagnostics.OK, 'tracking')


def test_estimates_stale_on_arrival_say_so_and_name_the_clock(controller_factory):
    node = controller_factory(use_sim_time=False)     # wall clock; the estimates stamped in simulated time
    _feed(node, 50, clock=False)
    level, message, values = node._report()
    assert level == diagnostics.ERROR and 'stale on arrival' in message and 'use_sim_time' in message, message
    assert values['stale_estimates'] == 50


def test_every_estimate_refused_is_an_error_with_the_reasons(controller_factory):
    node = controller_factory()
    _feed(node, 10)
    node._report()
    _feed(node, 30, start=10, theta=1e9)              # implausible angles
    level, message, _ = node._report()
    assert level == diagnostics.ERROR and message == 'every estimate refused since the last report (30 implausible)'


def test_duplicates_from_a_second_publisher_are_a_warning(controller_factory):
    node = controller_factory()
    _feed(node, 40, twice=True)
    level, message, _ = node._report()
    assert level == diagnostics.WARN and message.startswith('40 duplicate_stamp and 0 out_of_order'), message
    _feed(node, 10, start=40)                          # one publisher again
    assert node._report()[:2] == (diagnostics.OK, 'tracking')


def test_a_silent_estimator_is_an_error_although_simulated_time_stands_still(controller_factory):
    node = controller_factory()
    _feed(node, 50)
    node.wall_last_input -= SILENT_AFTER + 14.6           # the estimator was killed 15.6 s of wall time ago
    level, message, values = node._report()
    assert level == diagnostics.ERROR and message.startswith('estimator silent: no estimate on '
                                                             '/rukf/state_estimate for 15.6 s'), message
    assert values['mode'] == 'normal'                      # the watchdog's clock (simulated) has not moved
