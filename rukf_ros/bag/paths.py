"""Paths of a bag on disk that a command may meet: FIFOs, devices, symlink loops, an input inside an output.

A bag's files must be regular files: opening a FIFO for reading waits for a writer that never comes, so
:func:`read_regular` opens without waiting (``O_NONBLOCK``) and checks what it opened before reading. A
symlink loop makes :meth:`pathlib.Path.resolve` raise ``RuntimeError`` (Python < 3.13); :func:`resolved`
turns it into a :class:`BagError`. :func:`overlaps` is the rule that keeps every command's output off its
input: neither may be the other or lie inside it.
"""
import errno
import os
import stat
from pathlib import Path

from .errors import BagError

_KINDS = ((stat.S_ISDIR, 'a directory'), (stat.S_ISFIFO, 'a FIFO'), (stat.S_ISSOCK, 'a socket'),
          (stat.S_ISCHR, 'a character device'), (stat.S_ISBLK, 'a block device'))


def _kind(mode: int) -> str:
    return next((name for test, name in _KINDS if test(mode)), 'not a regular file')


def _os_problem(exc: OSError) -> str:
    if exc.errno == errno.ELOOP:
        return 'is a symlink loop'
    if exc.errno == errno.ENOENT:
        return 'missing'
    return f'cannot be read: {exc.strerror}'


def read_regular(path) -> bytes:
    """The bytes of ``path``, which must be a regular file (a :class:`BagError` otherwise, without waiting)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise BagError(path, _os_problem(exc)) from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise BagError(path, f'is {_kind(mode)}, not a regular file')
        os.set_blocking(fd, True)
        with os.fdopen(fd, 'rb', closefd=False) as stream:
            return stream.read()
    except OSError as exc:
        raise BagError(path, _os_problem(exc)) from None
    finally:
        os.close(fd)


def check_regular(path) -> None:
    """A :class:`BagError` unless ``path`` is (or links to) a regular file."""
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise BagError(path, _os_problem(exc)) from None
    if not stat.S_ISREG(mode):
        raise BagError(path, f'is {_kind(mode)}, not a regular file')


def resolved(path) -> Path:
    """``Path(path).resolve()``; a symlink loop is a :class:`BagError` naming ``path``."""
    try:
        return Path(path).resolve()
    except RuntimeError:   # Python < 3.13: "Symlink loop from ..."
        raise BagError(path, 'is a symlink loop') from None
    except OSError as exc:
        raise BagError(path, _os_problem(exc)) from None


def overlaps(first, second) -> bool:
    """Whether ``first`` and ``second`` are the same path or one lies inside the other (symlinks resolved)."""
    a, b = resolved(first), resolved(second)
    return a == b or a in b.parents or b in a.parents


def check_directory(path, problem: str = 'not a bag directory') -> None:
    """A :class:`BagError` unless ``path`` is (or links to) a directory; a symlink loop says so."""
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise BagError(path, 'is a symlink loop') from None
        raise BagError(path, problem) from None
    if not stat.S_ISDIR(mode):
        raise BagError(path, problem)
