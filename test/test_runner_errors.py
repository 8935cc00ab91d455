"""rukf-closed-loop on bad arguments and an unusable output: one line on stderr, exit status 2, no traceback,
before any node starts; and on a disk that fills up during the run: a clean end with a summary that says why.

The read-only filesystem and the full disk are small tmpfs mounts (needs root and mount; skipped with the reason
otherwise).
"""
import json
import shutil
import subprocess
import sys

import pytest
from tmpfs import mounted_tmpfs

from rukf_ros.bag.recover import recover
from rukf_ros.runner import closed_loop


def _main(capfd, *argv):
    try:
        code = closed_loop.main([str(a) for a in argv])
    except SystemExit as exc:     # argparse
        code = exc.code
    out, err = capfd.readouterr()
    return code, out, err


def _assert_one_line(code, err, *words):
    assert code == 2, err
    assert err.count('\n') == 1 and 'Traceback' not in err, err
    assert err.startswith('rukf-closed-loop: '), err
    for word in words:
        assert word in err, err


@pytest.mark.parametrize('option, value', [('--drain', '-1'), ('--drain', 'nan'), ('--drain', 'inf'),
                                           ('--startup-timeout', '0'), ('--startup-timeout', '-5'),
                                           ('--duration', '-1'), ('--duration', 'nan'),
                                           ('--real-time-factor', 'nan'), ('--horizon', '0')])
def test_bad_numbers_are_refused_before_the_run(tmp_path, capfd, option, value):
    code, out, err = _main(capfd, '--duration', '1', '--no-record', option, value, '--output', tmp_path / 'run',
                           '--quiet')
    _assert_one_line(code, err, option, value)
    assert not (tmp_path / 'run').exists()     # refused before anything was started or created


def test_a_prefix_program_that_does_not_exist_is_one_line(tmp_path, capfd):
    code, out, err = _main(capfd, '--prefix', 'motor_sim=/nonexistent/prog -x', '--output', tmp_path / 'run',
                           '--quiet', '--no-record', '--duration', '1')
    _assert_one_line(code, err, '--prefix motor_sim', '/nonexistent/prog', 'no such program')
    assert not (tmp_path / 'run').exists()


@pytest.mark.parametrize('layout', [[], ['--compose'], ['--compose', 'estimation']])
def test_a_recorder_in_a_loop_that_is_not_in_one_process_is_one_line(tmp_path, capfd, layout):
    code, out, err = _main(capfd, '--recorder', 'loop', *layout, '--output', tmp_path / 'run', '--quiet',
                           '--duration', '1')
    _assert_one_line(code, err, '--recorder loop', '--compose fused')
    assert not (tmp_path / 'run').exists()


def test_an_output_under_a_file_is_one_line(tmp_path, capfd):
    code, out, err = _main(capfd, '--output', '/dev/null/run', '--quiet', '--no-record', '--duration', '1')
    _assert_one_line(code, err, '--output /dev/null/run', 'Not a directory')


def test_an_output_on_a_read_only_filesystem_is_one_line(capfd):
    with mounted_tmpfs('1m', 'ro') as read_only:
        code, out, err = _main(capfd, '--output', read_only / 'run', '--quiet', '--no-record', '--duration', '1')
        _assert_one_line(code, err, f'--output {read_only / "run"}', 'Read-only file system')
        code, out, err = _main(capfd, '--output', read_only, '--quiet', '--no-record', '--duration', '1')
        _assert_one_line(code, err, f'--output {read_only}', 'Read-only file system')


def test_a_disk_that_fills_up_ends_the_run_cleanly_with_a_summary_that_says_why(tmp_path):
    """3 MB hold about 9 s of the recorded loop: the recorder hits ENOSPC mid-run. The run must stop by
    itself (no traceback anywhere, every node gone), write a summary.json that names the cause, and leave a
    bag that recover salvages."""
    with mounted_tmpfs('3m') as disk:
        run = disk / 'run'
        done = subprocess.run([sys.executable, '-m', 'rukf_ros.runner.closed_loop', '--duration', '60',
                               '--output', str(run), '--quiet'], capture_output=True, text=True, timeout=900)
        assert 'Traceback' not in done.stdout + done.stderr, done.stdout + done.stderr
        assert done.returncode == 1, done.stdout + done.stderr
        summary = json.loads((run / 'summary.json').read_text())
        assert 'No space left on device' in summary['stopped_because'], summary['stopped_because']
        assert summary['stopped_because'].startswith('recorder'), summary['stopped_because']
        assert summary['exit_codes']['recorder'] == 1
        assert 0 < summary['duration_sim'] < 60
        assert 'No space left on device' in done.stdout      # the printed summary says it too
        for name in ('motor_sim', 'rukf_estimator', 'controller'):
            assert summary['exit_codes'][name] == 0, summary['exit_codes']
        # The bag lost at most what the disk could not take: recover (on a disk with room) salvages what was
        # flushed.
        shutil.copytree(run / 'bag', tmp_path / 'bag')
    report = recover(tmp_path / 'bag')
    assert report.message_count > 10_000, report.summary()
