"""One clock per process: a container's nodes all run on the clock motor_sim stamps with (or on the
``use_sim_time`` given), and a contradicting ``use_sim_time`` is refused in one line (rukf_ros.nodes.shared_clock).

The container runs in this process (the documented ``closed_loop_container`` command of docs/launch.md): with
mixed clocks every estimate was ~1.8e9 s old (wall time minus simulated time) and refused as stale."""
import os
import signal
import threading
from pathlib import Path

import pytest

from rukf_ros.nodes.shared_clock import plan_clock
from rukf_ros.nodes.stats import parse_stats_line

CONFIG = Path(__file__).resolve().parents[1] / 'config'
DURATION = 1.0
#: Wall seconds after which a container that should have refused is stopped as by Ctrl-C (liveness bound only).
REFUSAL_BOUND = 60.0


def _params_files():
    return ['--params-file', str(CONFIG / 'motor_sim.yaml'), '--params-file', str(CONFIG / 'rukf_estimator.yaml'),
            '--params-file', str(CONFIG / 'controller.yaml')]


def _stats(text: str) -> dict:
    found = {}
    for line in text.splitlines():
        stats = parse_stats_line(line)
        if stats is not None:
            found[stats['node']] = stats
    return found


def test_the_documented_closed_loop_container_runs_every_node_on_motor_sims_clock(capfd):
    from rukf_ros.nodes.container import closed_loop_main
    code = closed_loop_main(['closed_loop_container', '--ros-args', *_params_files(),
                             '-p', 'motor_sim:real_time_factor:=1.0', '-p', f'motor_sim:duration:={DURATION}'])
    out, err = capfd.readouterr()
    assert code == 0, err
    stats = _stats(out)
    latency = stats['rukf_estimator']['latency']
    # Stamps and the estimator's clock are both simulated time within the run, however slow the machine:
    # an estimate can be at most the run's length old (mixed clocks: ~1.8e9 s).
    assert latency['count'] > 0, stats['rukf_estimator']
    assert abs(latency['p50']) <= DURATION and abs(latency['max']) <= DURATION, latency
    assert stats['motor_sim']['received']['/motor/torque_command'] > 0, stats['motor_sim']


@pytest.mark.parametrize('main, extra, culprit', [
    ('closed_loop_main', ['-p', 'rukf_estimator:use_sim_time:=false'], 'rukf_estimator'),
    ('closed_loop_main', ['-p', 'motor_sim:publish_clock:=false', '-p', 'controller:use_sim_time:=true'],
     'controller'),
    ('main', ['-p', 'rukf_estimator:use_sim_time:=true', '-p', 'controller:use_sim_time:=false'], 'controller'),
])
def test_a_container_refuses_a_contradicting_use_sim_time_in_one_line(capfd, main, extra, culprit):
    from rukf_ros.nodes import container
    stopper = threading.Timer(REFUSAL_BOUND, os.kill, (os.getpid(), signal.SIGINT))
    stopper.start()
    try:
        code = getattr(container, main)(['container', '--ros-args', *extra, '-p', 'motor_sim:duration:=0.2'])
    finally:
        stopper.cancel()
    _, err = capfd.readouterr()
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1, err
    assert 'use_sim_time' in lines[0] and culprit in lines[0], lines


def test_nodes_not_told_follow_the_clock_driver():
    assert plan_clock(('motor_sim', True, None), {'rukf_estimator': None, 'controller': None}) == (
        {'rukf_estimator': True, 'controller': True}, None)
    assert plan_clock(('motor_sim', False, None), {'rukf_estimator': None, 'controller': False}) == (
        {'rukf_estimator': False}, None)
    # motor_sim's own use_sim_time is irrelevant to the stamps it publishes /clock with ...
    assert plan_clock(('motor_sim', True, True), {'controller': True}) == ({}, None)
    # ... but on its wall clock with use_sim_time its node clock would wait for a /clock nobody publishes.
    plan, reason = plan_clock(('motor_sim', False, True), {'controller': None})
    assert plan == {} and 'use_sim_time' in reason and 'publish_clock' in reason


def test_without_a_driver_the_given_clock_is_everyones():
    assert plan_clock(None, {'rukf_estimator': True, 'controller': None}) == ({'controller': True}, None)
    assert plan_clock(None, {'rukf_estimator': None, 'controller': None}) == ({}, None)
    plan, reason = plan_clock(None, {'rukf_estimator': True, 'controller': False, 'recorder': None})
    assert plan == {} and 'rukf_estimator true' in reason and 'controller false' in reason
