"""A SIGKILLed rukf-closed-loop takes its nodes with it: every node process (separate, or composed with
--compose all) stops by itself, and the recorder closes its bag with a footer (the bag reads without recover).

Liveness only: the timeouts are generous upper bounds, nothing depends on how fast the machine is.
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rukf_ros.bag.reader import BagReader
from rukf_ros.bag_tools.cli import main as rukf_bag


def _children(pid: int):
    """Pids whose parent is ``pid``."""
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / 'stat').read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    """Running (a zombie nobody reaped has stopped)."""
    try:
        state = (Path('/proc') / str(pid) / 'stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state not in ('Z', 'X')


def _wait(predicate, timeout: float, period: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return predicate()


@pytest.mark.parametrize('compose, processes', [(None, 4), ('all', 2)], ids=['separate', 'compose-all'])
def test_nodes_stop_and_the_bag_is_closed_when_the_runner_is_killed(tmp_path, capsys, compose, processes):
    run = tmp_path / 'run'
    argv = [sys.executable, '-m', 'rukf_ros.runner.closed_loop', '--duration', '3600', '--output', str(run)]
    argv += ['--compose', compose] if compose else []
    runner = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    nodes = []
    try:
        started = runner.stdout.readline()          # printed once every process has been started
        assert 'started' in started, started
        mcap = run / 'bag' / 'bag_0.mcap'
        # Recording: the first chunks are on disk (flushed every 0.5 s once messages flow).
        assert _wait(lambda: mcap.exists() and mcap.stat().st_size > 50_000, timeout=300), 'nothing recorded'
        nodes = _children(runner.pid)
        assert len(nodes) == processes, nodes
        runner.send_signal(signal.SIGKILL)
        runner.wait(timeout=30)
        assert _wait(lambda: not any(_alive(pid) for pid in nodes), timeout=120), \
            [pid for pid in nodes if _alive(pid)]
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait()
        for pid in nodes:              # a failed run must not leave its nodes behind
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
    # Closed by the recorder: whole files (footer, summary) and a final metadata.yaml that agrees with them.
    assert rukf_bag(['info', str(run / 'bag')]) == 0, capsys.readouterr()
    reader = BagReader(run / 'bag')
    assert 'rukf_ros.state' not in reader.metadata.custom_data     # set while recording, removed at close
    assert reader.metadata.message_count > 1000
