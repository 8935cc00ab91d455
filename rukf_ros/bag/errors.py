"""The one error type of the bag layer.

Every problem with a bag on disk (missing or malformed metadata.yaml, truncated or corrupted .mcap, a
topic missing or of the wrong type) is a :class:`BagError` that names the file and the problem, so the
``rukf-bag`` command line can print it as one line and exit non-zero.
"""
from pathlib import Path


class BagError(Exception):
    """A bag file is missing, malformed or lacks what a command needs.

    ``str(error)`` is ``"<file>: <problem>"``.
    """

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = ' '.join(str(problem).split())  # one line, whatever the cause said
        super().__init__(f'{self.path}: {self.problem}')
