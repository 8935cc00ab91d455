"""scripts/bootstrap.sh, the set-up both README commands run first: on a copy of it in a throwaway project whose
lock file holds only what an editable install needs (wheel, from pip's cache or PyPI).

Two first runs at once (scripts/main.sh in one terminal, scripts/test.sh in another) used to build one venv
together: pip in both, and a broken environment ('set-up failed'). The set-up now holds a lock; the second run
waits and finds the environment ready.
"""
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _project(tmp_path: Path) -> Path:
    root = tmp_path / 'project'
    (root / 'scripts').mkdir(parents=True)
    shutil.copy(REPO / 'scripts' / 'bootstrap.sh', root / 'scripts' / 'bootstrap.sh')
    (root / 'requirements.lock').write_text('wheel==0.45.1\n')
    (root / 'setup.py').write_text("from setuptools import setup\nsetup(name='bootstrap_probe', version='0', "
                                   "py_modules=[])\n")
    (root / 'setup.cfg').write_text('')
    return root


def _start(root: Path) -> subprocess.Popen:
    command = '. scripts/bootstrap.sh && python -c "import sys; print(sys.prefix)"'
    return subprocess.Popen(['bash', '-c', command], cwd=root, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={'PATH': '/usr/bin:/bin', 'PYTHON': sys.executable})


def test_two_first_runs_at_once_set_up_one_environment(tmp_path):
    root = _project(tmp_path)
    first = _start(root)
    time.sleep(0.3)            # the second starts while the first is creating the venv
    second = _start(root)
    outputs = [process.communicate(timeout=300) for process in (first, second)]
    for process, (out, err) in zip((first, second), outputs):
        assert process.returncode == 0, err
        assert out.strip() == str(root / '.venv')
    set_ups = sum(err.count('setting up the virtual environment') for _, err in outputs)
    assert set_ups == 1, [err for _, err in outputs]
    # A third run reuses it without a word.
    third = _start(root)
    out, err = third.communicate(timeout=60)
    assert third.returncode == 0 and 'setting up' not in err
