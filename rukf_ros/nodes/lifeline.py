"""A node process stops when the process that started it dies, however it dies (SIGKILL included).

The starter (:class:`rukf_ros.runner.processes.NodeProcess`) keeps the write end of a pipe and passes the read
end to each node process, named in ``RUKF_LIFELINE=<fd>:<inode>``; nothing is ever written. When the starter
dies, the kernel closes its end and the read returns end-of-file: :func:`watch` then asks the node to stop as
SIGINT would (the recorder closes its bag with a footer), with stdout sent to /dev/null (nobody reads it any
more, and the stats line must not fail on a broken pipe). A node that has not stopped ``GRACE`` seconds later
exits anyway. The inode check makes a descriptor closed on the way (``sudo`` as a ``--prefix``) and reused by
something else harmless: the node then simply has no lifeline, as when started by hand.
"""
import os
import stat
import threading
from collections.abc import Callable

VARIABLE = 'RUKF_LIFELINE'
#: Seconds a node may take to stop cleanly after its starter died.
GRACE = 20.0
EXIT_ORPHANED = 1


def describe(read_fd: int) -> str:
    """The ``RUKF_LIFELINE`` value for the read end ``read_fd`` of the starter's pipe."""
    return f'{read_fd}:{os.fstat(read_fd).st_ino}'


def _lifeline_fd(value: str | None) -> int | None:
    """The descriptor named by ``value`` if it is still that pipe, else None."""
    try:
        fd_text, inode_text = (value or '').split(':')
        fd, inode = int(fd_text), int(inode_text)
        status = os.fstat(fd)
    except (ValueError, OSError):
        return None
    return fd if stat.S_ISFIFO(status.st_mode) and status.st_ino == inode else None


def watch(request_stop: Callable[[], None], environ=os.environ) -> threading.Thread | None:
    """Start watching the lifeline named in ``environ`` (taken out of it, so that nothing this process starts
    inherits it); returns the watching thread, or None without a lifeline."""
    fd = _lifeline_fd(environ.pop(VARIABLE, None))
    if fd is None:
        return None
    os.set_inheritable(fd, False)

    def wait_for_starter_death() -> None:
        try:
            while os.read(fd, 1):   # nothing is written; data would not be a death
                pass
        except OSError:
            return                  # not readable after all: no lifeline
        _silence_stdout()
        request_stop()
        threading.Event().wait(GRACE)
        os._exit(EXIT_ORPHANED)

    thread = threading.Thread(target=wait_for_starter_death, name='lifeline', daemon=True)
    thread.start()
    return thread


def _silence_stdout() -> None:
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)
