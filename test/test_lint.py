"""Lint and types as part of the suite: ruff over the whole repository with the settings of ruff.toml, and mypy on
the numerical core with those of mypy.ini. A new warning or type error fails the run and names file and line."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _ruff() -> str:
    # The pinned ruff of requirements.lock, next to this interpreter (the venv's bin/).
    candidate = Path(sys.executable).with_name('ruff')
    return str(candidate) if candidate.exists() else (shutil.which('ruff') or 'ruff')


def test_ruff_finds_nothing():
    result = subprocess.run([_ruff(), 'check', '--no-cache', '--output-format', 'concise', str(REPO)],
                            cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_ruff_fails_on_a_lint_error(tmp_path):
    # The check above can fail: the same command flags an unused import.
    bad = tmp_path / 'bad.py'
    bad.write_text('import os\n')
    result = subprocess.run([_ruff(), 'check', '--no-cache', '--config', str(REPO / 'ruff.toml'), str(bad)],
                            capture_output=True, text=True)
    assert result.returncode == 1 and 'F401' in result.stdout


def _mypy() -> str:
    # The pinned mypy of requirements.lock, next to this interpreter: a missing one is a broken environment.
    candidate = Path(sys.executable).with_name('mypy')
    assert candidate.exists(), f'{candidate} missing: install requirements.lock (pip install -r requirements.lock)'
    return str(candidate)


def _run_mypy(*args: str) -> subprocess.CompletedProcess:
    # No cache: every run checks from scratch (a few seconds) and leaves nothing in the tree.
    return subprocess.run([_mypy(), '--config-file', str(REPO / 'mypy.ini'), '--cache-dir', os.devnull, *args],
                          cwd=REPO, capture_output=True, text=True)


def test_mypy_finds_nothing_in_the_core():
    result = _run_mypy()                  # the packages listed as `files` in mypy.ini
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'Success' in result.stdout, result.stdout


def test_mypy_fails_on_a_type_error(tmp_path):
    # The check above can fail: the same configuration flags a str assigned to an int.
    bad = tmp_path / 'bad.py'
    bad.write_text("count: int = 'three'\n")
    result = _run_mypy(str(bad))
    assert result.returncode == 1 and '[assignment]' in result.stdout, result.stdout + result.stderr
