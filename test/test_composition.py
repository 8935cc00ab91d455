"""Composition: rukf_estimator, controller and recorder as nodes of one process (estimation_container, one
context, one executor for estimator and controller), started by ``rukf-closed-loop --compose``; and the whole
sample loop, motor_sim with them (closed_loop_container, motor_sim's loop spinning the executor of all three),
started by ``rukf-closed-loop --compose all``.

The fast layout, ``--compose fused`` (fused_loop), holds the same three nodes in one process and one loop and
hands each message on by a direct call, every topic still published for observers: its recording too must be
the same, byte for byte, with the recorder in the loop's process (its default) or in a process of its own.

Lock-step is deterministic, so the composed graph must give the same estimates and commands, byte for byte,
as the graph of separate processes; nothing may be lost, and every node still reports its statistics."""
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from rukf_ros.nodes import topics

RUNNER = 'import sys; from rukf_ros.runner.closed_loop import main; sys.exit(main())'
SECONDS = 3.0


def _run(output: Path, *extra) -> dict:
    done = subprocess.run([sys.executable, '-c', RUNNER, '--output', str(output), '--quiet',
                           '--duration', str(SECONDS), *extra], capture_output=True, text=True, timeout=600)
    assert (output / 'summary.json').is_file(), done.stdout + done.stderr
    return json.loads((output / 'summary.json').read_text())


def _payloads(bag: Path, topic: str):
    found = []
    for path in sorted(bag.glob('*.mcap')):
        with open(path, 'rb') as stream:
            found += [bytes(m.data) for _, _, m in make_reader(stream).iter_messages(topics=[topic])]
    return found


def test_composed_graphs_equal_separate_processes_bit_for_bit(tmp_path):
    composed = _run(tmp_path / 'composed', '--compose')
    whole_loop = _run(tmp_path / 'whole_loop', '--compose', 'all')
    fused = _run(tmp_path / 'fused', '--compose', 'fused')
    fused_apart = _run(tmp_path / 'fused_apart', '--compose', 'fused', '--recorder', 'process')
    separate = _run(tmp_path / 'separate')
    for summary in (composed, whole_loop, fused, fused_apart, separate):
        assert all(code == 0 for code in summary['exit_codes'].values()), summary['exit_codes']
        assert summary['lost_total'] == 0 and not summary['missing_stats'], (
            [m for m in summary['messages'] if m['lost']], summary['missing_stats'])
        # Every topic of the bag is counted, the clock too: lock-step loses no tick in any layout.
        clock, = [m for m in summary['messages'] if m['topic'] == topics.CLOCK]
        assert clock['subscriber'] == 'recorder' and clock['received'] == clock['published'] >= SECONDS * 1000, clock
    assert set(composed['exit_codes']) == set(composed['cpu_seconds']) == {'motor_sim', 'estimation_container'}
    assert set(whole_loop['exit_codes']) == set(whole_loop['cpu_seconds']) == {'closed_loop_container', 'recorder'}
    assert set(fused['exit_codes']) == set(fused['cpu_seconds']) == {'fused_loop'}
    assert set(fused_apart['exit_codes']) == {'fused_loop', 'recorder'}
    for summary in (whole_loop, fused, fused_apart):
        assert {row['publisher'] for row in summary['messages']} >= {'motor_sim', 'rukf_estimator', 'controller'}
    # Handed over in the process, still counted per subscriber: every sample reached the next node.
    handed = {(m['topic'], m['subscriber']): m['received'] for m in fused['messages']}
    assert handed[(topics.ENCODER, 'rukf_estimator')] == handed[(topics.TORQUE_COMMAND, 'motor_sim')] >= SECONDS * 1000
    for topic in (topics.ENCODER, topics.STATE_ESTIMATE, topics.FRICTION_PARAMETERS, topics.TORQUE_COMMAND):
        reference = _payloads(Path(separate['recording']), topic)
        assert len(reference) >= SECONDS * 1000 - 1, topic
        for summary in (composed, whole_loop, fused, fused_apart):
            assert _payloads(Path(summary['recording']), topic) == reference, topic


def test_the_compose_option_names_its_choices(tmp_path):
    done = subprocess.run([sys.executable, '-c', RUNNER, '--output', str(tmp_path), '--compose', 'everything'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "'estimation', 'all'" in done.stderr, done.stderr


def test_container_refuses_a_bad_parameter_in_one_line(tmp_path):
    done = subprocess.run([sys.executable, '-c', 'import sys; from rukf_ros.nodes.container import main; '
                           'sys.exit(main())', '--ros-args', '-p', 'rukf_estimator:horizon:=0'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and 'horizon' in lines[0], done.stderr


@pytest.mark.parametrize('item', ['estimation_container=', 'planner=nice'])
def test_prefix_names_the_containers_too(item):
    from rukf_ros.runner.orchestration import parse_prefixes
    assert parse_prefixes(['estimation_container=nice -n 1']) == {'estimation_container': ['nice', '-n', '1']}
    assert parse_prefixes(['closed_loop_container=taskset -c 1']) == {'closed_loop_container': ['taskset', '-c', '1']}
    with pytest.raises(SystemExit):
        parse_prefixes([item])


@pytest.mark.parametrize('layout', ['all', 'fused'])
def test_interrupting_the_whole_loop_loses_no_message_between_its_nodes(tmp_path, layout):
    # Ctrl-C while the loop runs: an estimate published inside the container (or, fused, handed over but not yet
    # delivered) when the signal came, must still reach the controller before the process exits.
    output = tmp_path / 'interrupted'
    process = subprocess.Popen([sys.executable, '-c', RUNNER, '--output', str(output), '--duration', '600',
                                '--no-record', '--compose', layout],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        for line in process.stdout:       # the progress line after 10 wall s: the loop is running
            if 'simulated' in line and ' of 600 s' in line:
                break
        process.send_signal(signal.SIGINT)
        process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    summary = json.loads((output / 'summary.json').read_text())
    assert summary['interrupted'] and summary['duration_sim'] > 0
    assert summary['lost_total'] == 0, [m for m in summary['messages'] if m['lost']]
