"""Node processes for the closed-loop runner and the tests: start, watch, stop, collect stats.

A node runs in the same interpreter as its starter (``python -c "from rukf_ros.nodes.<name> import
main; ..."``), so the runner and the nodes always run the same code whether rukf_ros is installed
into a venv or by colcon. Each process gets a session of its own: a Ctrl-C at the terminal reaches
only the runner, which then stops the nodes in the right order. Each also gets the read end of this
process's lifeline pipe (:mod:`rukf_ros.nodes.lifeline`): if this process dies, even by SIGKILL, the nodes
stop by themselves.
"""
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from rukf_ros.nodes import lifeline
from rukf_ros.nodes.stats import parse_stats_line

_lifeline_lock = threading.Lock()
_lifeline = {}   # pid -> (read end, write end): a forked child makes its own


def _lifeline_read_end() -> int:
    """The read end of this process's lifeline pipe; the write end stays open (unused) until it exits."""
    with _lifeline_lock:
        if os.getpid() not in _lifeline:
            _lifeline[os.getpid()] = os.pipe()
        return _lifeline[os.getpid()][0]


def ros_value(value) -> str:
    """A parameter value in ``-p name:=value`` syntax (YAML)."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(f'"{v}"' if isinstance(v, str) else ros_value(v) for v in value) + ']'
    return str(value)


def node_command(module: str, params: Mapping[str, object] = (), params_files: Sequence[str] = (),
                 ros_args: Sequence[str] = (), program_args: Sequence[str] = (), function: str = 'main') -> list[str]:
    """argv starting ``rukf_ros.nodes.<module>:<function>`` with ``program_args`` and then ROS arguments."""
    code = f'import sys; from rukf_ros.nodes.{module} import {function}; sys.exit({function}())'
    argv = [sys.executable, '-c', code, *program_args, '--ros-args']
    for path in params_files:
        argv += ['--params-file', str(path)]
    for name, value in dict(params).items():
        argv += ['-p', f'{name}:={ros_value(value)}']
    argv += list(ros_args)
    return argv


class NodeProcess:
    """One node process. stdout is read by a thread (the ``RUKF_STATS`` line is kept, the rest
    goes to ``<log_dir>/<name>.out``); stderr goes to ``<log_dir>/<name>.log``."""

    def __init__(self, name: str, argv: Sequence[str], log_dir: Path,
                 env: Mapping[str, str] | None = None):
        self.name = name
        self.argv = list(argv)
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.stats: dict | None = None                 # the last RUKF_STATS line
        self.stats_by_node: dict[str, dict] = {}         # every node's (a container prints several)
        self.lines: list[str] = []
        self.cpu_seconds: float | None = None   # user + system, known once it has exited
        #: Why a log of this process could not be written in full (a full disk), else None.
        self.log_error: str | None = None
        self._stderr = open(self.log_dir / f'{name}.log', 'w', encoding='utf-8')
        life = _lifeline_read_end()
        environment = dict(os.environ if env is None else env)
        environment[lifeline.VARIABLE] = lifeline.describe(life)
        try:
            self.process = subprocess.Popen(
                self.argv, stdout=subprocess.PIPE, stderr=self._stderr, stdin=subprocess.DEVNULL,
                text=True, bufsize=1, env=environment, start_new_session=True, pass_fds=(life,))
        except OSError:
            self._stderr.close()
            raise
        self._reader = threading.Thread(target=self._read, name=f'{name}-stdout', daemon=True)
        self._reader.start()

    def _read(self) -> None:
        """Keep every line (the stats line above all) and copy it to ``<name>.out`` while the disk takes it: a
        reader that stopped would leave the node blocked on a full pipe."""
        out = self._open_log(f'{self.name}.out')
        for line in self.process.stdout:
            stats = parse_stats_line(line)
            if stats is not None:
                self.stats = stats
                self.stats_by_node[str(stats.get('node', self.name))] = stats
            self.lines.append(line)
            if out is not None:
                try:
                    out.write(line)
                    out.flush()
                except OSError as exc:
                    self.log_error = f'{self.name}.out: {exc.strerror or exc}'
                    out = self._close_quietly(out)
        if out is not None:
            self._close_quietly(out)

    def _open_log(self, name: str):
        try:
            return open(self.log_dir / name, 'w', encoding='utf-8')
        except OSError as exc:
            self.log_error = f'{name}: {exc.strerror or exc}'
            return None

    @staticmethod
    def _close_quietly(stream) -> None:
        try:
            stream.close()
        except OSError:     # what it still buffered cannot be written either
            pass

    def _reap(self) -> bool:
        """Collect the exit status (and the CPU time it used) if the process has ended."""
        if self.process.returncode is not None:
            return True
        try:
            pid, status, usage = os.wait4(self.process.pid, os.WNOHANG)
        except ChildProcessError:      # reaped elsewhere: only the exit code is left
            self.process.poll()
            return self.process.returncode is not None
        if pid == 0:
            return False
        self.process.returncode = os.waitstatus_to_exitcode(status)
        self.cpu_seconds = usage.ru_utime + usage.ru_stime
        return True

    @property
    def returncode(self) -> int | None:
        self._reap()
        return self.process.returncode

    def running(self) -> bool:
        return not self._reap()

    def signal(self, sig: int = signal.SIGINT) -> None:
        if self.running():
            self.process.send_signal(sig)

    def wait(self, timeout: float | None = None) -> int | None:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._reap():
            if deadline is not None and time.monotonic() > deadline:
                return None
            time.sleep(0.01)
        self._reader.join(timeout=5.0)
        return self.process.returncode

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL, each after ``timeout``; returns the exit code."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            self.signal(sig)
            code = self.wait(timeout)
            if code is not None:
                break
        self._stderr.close()
        return self.process.returncode

    def stderr_text(self) -> str:
        try:
            return (self.log_dir / f'{self.name}.log').read_text(encoding='utf-8', errors='replace')
        except OSError:
            return ''

    def stderr_tail(self, lines: int = 3) -> list[str]:
        """The last ``lines`` non-empty lines the process wrote to stderr."""
        return [line for line in self.stderr_text().splitlines() if line.strip()][-lines:]


def child_environment(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """The runner's environment for node processes: unbuffered output, one BLAS thread."""
    env = dict(os.environ)
    env.setdefault('PYTHONUNBUFFERED', '1')
    env.setdefault('OPENBLAS_NUM_THREADS', '1')
    env.setdefault('OMP_NUM_THREADS', '1')
    env.update(extra or {})
    return env


def wait_until(predicate, timeout: float, period: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return bool(predicate())
