"""Where a run's numbers come from: the commit of the code that made them and the command that redoes it.

Each run record carries ``provenance`` (``commit``: the ``git rev-parse HEAD`` of the checkout the package runs
from, ``'unknown'`` outside one; ``dirty``: the code that decides the numbers had uncommitted changes) and
``command`` (the ``rukf-experiment run`` line that simulates the same configuration). A report built from runs is
*current* when every run was made at one clean commit and none of :data:`CODE_PATHS` has changed between that
commit and the checkout's HEAD; otherwise it is *stale* and says so in its header (:func:`stale_banner`).
"""
import subprocess
from pathlib import Path

#: What decides a run's numbers: the package and its pinned environment (docs and tests do not).
CODE_PATHS = ('rukf_ros', 'setup.py', 'setup.cfg', 'requirements.lock')
#: The start of the header line a stale report carries (written by the report tool, checked by the tests).
STALE_MARKER = '**Stale:**'
UNKNOWN = 'unknown'


def repository_root() -> Path:
    """The checkout the package runs from (for an installed, non-editable copy: wherever it lies)."""
    return Path(__file__).resolve().parents[2]


def _git(*args, root: Path | None = None) -> str | None:
    try:
        proc = subprocess.run(['git', '-C', str(root or repository_root()), *args], capture_output=True,
                              text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def code_version(root: Path | None = None) -> dict:
    """``{'commit': sha or 'unknown', 'dirty': bool}`` of the code in ``root`` (default: this checkout)."""
    commit = _git('rev-parse', 'HEAD', root=root)
    if not commit:
        return {'commit': UNKNOWN, 'dirty': False}
    status = _git('status', '--porcelain', '--', *CODE_PATHS, root=root)
    return {'commit': commit, 'dirty': bool(status)}


def describe(version: dict) -> str:
    """``abc1234`` or ``abc1234 + uncommitted changes`` (``'unknown'`` when not recorded)."""
    commit = version.get('commit') or UNKNOWN
    text = commit[:12] if commit != UNKNOWN else 'not recorded'
    return text + (' + uncommitted changes' if version.get('dirty') else '')


def code_changed_since(commit: str, root: Path | None = None) -> bool | None:
    """Whether :data:`CODE_PATHS` differ between ``commit`` and the working tree of ``root``; ``None`` when git
    cannot tell (no checkout, unknown commit)."""
    if not commit or commit == UNKNOWN:
        return None
    proc = None
    try:
        proc = subprocess.run(['git', '-C', str(root or repository_root()), 'diff', '--quiet', commit, '--',
                               *CODE_PATHS], capture_output=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    return {0: False, 1: True}.get(proc.returncode)


def staleness(versions, root: Path | None = None) -> str | None:
    """Why runs made at ``versions`` (their ``provenance`` dicts) do not stand for the code now, or ``None``
    when they do."""
    versions = list(versions)
    if not versions:
        return 'no runs'
    commits = {v.get('commit') or UNKNOWN for v in versions}
    if UNKNOWN in commits:
        return 'the runs do not record the commit they were made at'
    if any(v.get('dirty') for v in versions):
        return 'runs were made with uncommitted code changes'
    if len(commits) > 1:
        return f'the runs were made at {len(commits)} different commits'
    (commit,) = commits
    changed = code_changed_since(commit, root)
    if changed is None:
        return f'git cannot compare commit {commit[:12]} with the code here'
    if changed:
        return f'the code ({", ".join(CODE_PATHS)}) has changed since the runs\' commit {commit[:12]}'
    return None


def stale_banner(reason: str) -> str:
    """The header line of a stale report."""
    return (f'{STALE_MARKER} {reason}, so the numbers of this report may not be those of the code at this '
            'commit: rerun it before quoting them.')
