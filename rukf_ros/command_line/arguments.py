"""argparse value types and one-line usage errors, shared by the command-line tools.

* :func:`positive_float`, :func:`non_negative_float` (finite numbers), :func:`positive_int`,
  :func:`non_negative_int`: an option's ``type=``. A bad value is refused with a reason argparse puts after
  the option, e.g. ``argument --horizon: must be an integer >= 1, got '0'``, ``argument --skip: not a number: 'x'``.
* :class:`OneLineParser`: a usage error is one line on stderr, ``<prog>: <message> (see --help)``, its
  white space folded, exit status 2 (``rukf-bag``, ``rukf-closed-loop``); :class:`PlainOneLineParser`:
  argparse's own line, ``<prog>: error: <message>`` (``rukf-experiment``). Both drop the usage block
  argparse prints first. The parsers of subcommands are of the parser's class (argparse's default), so
  they answer the same way.
"""
import argparse
import math
from typing import NoReturn

#: Exit status of a usage error (argparse's own).
USAGE_ERROR = 2


def _parsed(text: str, kind: type, noun: str):
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not {noun}: {text!r}') from None


def _refused(text: str, requirement: str) -> argparse.ArgumentTypeError:
    return argparse.ArgumentTypeError(f'must be {requirement}, got {text!r}')


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _parsed(text, float, 'a number')
    if not (math.isfinite(value) and value > 0):
        raise _refused(text, 'a finite number > 0')
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0 (a time in seconds, a time constant where 0 means off)."""
    value = _parsed(text, float, 'a number')
    if not (math.isfinite(value) and value >= 0):
        raise _refused(text, 'a finite number >= 0')
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (a count, a length)."""
    value = _parsed(text, int, 'an integer')
    if value < 1:
        raise _refused(text, 'an integer >= 1')
    return value


def non_negative_int(text: str) -> int:
    """An integer >= 0 (a seed, a count that may be none)."""
    value = _parsed(text, int, 'an integer')
    if value < 0:
        raise _refused(text, 'an integer >= 0')
    return value


class OneLineParser(argparse.ArgumentParser):
    """argparse whose usage error is one line, ``<prog>: <message> (see --help)``, exit status 2."""

    def error(self, message: str) -> NoReturn:
        """Print :meth:`error_line` for ``message`` to stderr and exit with status 2."""
        self.exit(USAGE_ERROR, self.error_line(message))

    def error_line(self, message: str) -> str:
        """What stderr gets for ``message`` (argparse's, which may span lines), ending in a newline."""
        return f'{self.prog}: {" ".join(message.split())} (see --help)\n'


class PlainOneLineParser(OneLineParser):
    """argparse's own error line, ``<prog>: error: <message>`` (its words as they are), exit status 2."""

    def error_line(self, message: str) -> str:
        """argparse's line for ``message``, ending in a newline."""
        return f'{self.prog}: error: {message}\n'
