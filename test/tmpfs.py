"""A small tmpfs for tests of full and read-only disks (needs root and mount; the test is skipped, saying why,
where that is impossible)."""
import subprocess
import tempfile
from contextlib import contextmanager
from pathlib import Path

import pytest


@contextmanager
def mounted_tmpfs(size: str, *options):
    """A tmpfs of ``size`` (``'3m'``) mounted on a fresh directory for the ``with`` block."""
    where = Path(tempfile.mkdtemp(prefix='rukf_tmpfs_'))
    done = subprocess.run(['mount', '-t', 'tmpfs', '-o', ','.join((f'size={size}',) + options), 'tmpfs',
                           str(where)], capture_output=True, text=True)
    if done.returncode != 0:
        where.rmdir()
        pytest.skip(f'cannot mount a tmpfs here (needs root and mount): {done.stderr.strip()}')
    try:
        yield where
    finally:
        subprocess.run(['umount', '-l', str(where)], check=False)
        where.rmdir()
