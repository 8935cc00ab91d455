"""Lint as part of the suite: ruff (pycodestyle errors/warnings and pyflakes) over the whole repository,
with the settings of ruff.toml (line length 120). A new warning fails the run and names file and line."""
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
