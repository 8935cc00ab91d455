"""rukf-bag on good and bad input: info figures, replay against an independent estimator loop, plots;
every command on every kind of broken bag exits non-zero with one line naming the file and the problem,
no traceback, and leaves the input untouched."""
import hashlib
import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from rukf_ros.bag import metadata as md
from rukf_ros.bag.reader import BagReader
from rukf_ros.bag.synthetic import write_run
from rukf_ros.bag.types import CLOCK, JOINT_STATE
from rukf_ros.bag.writer import BagWriter
from rukf_ros.bag_tools.cli import main
from rukf_ros.bag_tools.replay import ALPHA_NAMES
from rukf_ros.cdr import encode_clock
from rukf_ros.cdr import joint_state as jsc
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimator, FrictionEstimatorConfig


def digest(path) -> dict:
    root = Path(path)
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob('*')) if p.is_file()}


def run_cli(capsys, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


# --- bad bags ------------------------------------------------------------------------------------

def _good(tmp_path, name='good'):
    write_run(tmp_path / name, samples=200, chunk_size=2048)
    return tmp_path / name


def truncated(tmp_path):
    bag = _good(tmp_path)
    mcap = bag / 'good_0.mcap'
    os.truncate(mcap, mcap.stat().st_size // 2)
    return bag, 'good_0.mcap', 'truncated'


def corrupted(tmp_path):
    bag = _good(tmp_path)
    mcap = bag / 'good_0.mcap'
    data = bytearray(mcap.read_bytes())
    chunks, offset = [], 8   # walk the records (opcode u8, length u64) to find the chunks
    while offset + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, offset)
        if opcode == 0x06:
            chunks.append((offset, length))
        if opcode == 0x0F:   # data end: the summary follows
            break
        offset += 9 + length
    start, length = chunks[len(chunks) // 2]
    data[start + 9 + length - 40:start + 9 + length - 8] = bytes(range(32))
    mcap.write_bytes(bytes(data))
    return bag, 'good_0.mcap', 'corrupted record'


def damaged_footer(tmp_path):
    bag = _good(tmp_path)
    mcap = bag / 'good_0.mcap'
    data = bytearray(mcap.read_bytes())
    footer = len(data) - 8 - 29   # footer record (opcode, length u64, 20 bytes), then the closing magic
    data[footer + 1:footer + 9] = b'\xff' * 8
    mcap.write_bytes(bytes(data))
    return bag, 'good_0.mcap', 'damaged footer'


def bytes_appended(tmp_path):
    bag = _good(tmp_path)
    with open(bag / 'good_0.mcap', 'ab') as stream:
        stream.write(b'\x00' * 100)
    return bag, 'good_0.mcap', '100 bytes follow the closing magic'


def not_mcap(tmp_path):
    bag = _good(tmp_path)
    (bag / 'good_0.mcap').write_bytes(b'GIF89a' + bytes(100))
    return bag, 'good_0.mcap', 'not an MCAP file'


def missing_metadata(tmp_path):
    bag = _good(tmp_path)
    (bag / 'metadata.yaml').unlink()
    return bag, 'metadata.yaml', 'missing'


def malformed_yaml(tmp_path):
    bag = _good(tmp_path)
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9, [')
    return bag, 'metadata.yaml', 'not valid YAML'


def metadata_missing_key(tmp_path):
    bag = _good(tmp_path)
    document = yaml.safe_load((bag / 'metadata.yaml').read_text())
    del document['rosbag2_bagfile_information']['topics_with_message_count']
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(document))
    return bag, 'metadata.yaml', "missing key 'topics_with_message_count'"


def metadata_lists_a_missing_file(tmp_path):
    bag = _good(tmp_path)
    (bag / 'good_0.mcap').rename(bag / 'elsewhere.bin')
    return bag, 'good_0.mcap', 'missing'


def no_needed_topics(tmp_path):
    with BagWriter(tmp_path / 'clock_only') as writer:
        topic = writer.add_topic('/clock', CLOCK, [md.qos_profile()])
        for k in range(10):
            writer.write(topic, k * 1_000_000, encode_clock(k * 1_000_000))
    return tmp_path / 'clock_only', None, 'no topic /motor/encoder'


def wrong_type(tmp_path):
    with BagWriter(tmp_path / 'wrong') as writer:
        topic = writer.add_topic('/motor/encoder', CLOCK, [md.qos_profile()])
        torque = writer.add_topic('/motor/torque_command', JOINT_STATE, [md.qos_profile()])
        for k in range(10):
            writer.write(topic, k * 1_000_000, encode_clock(k * 1_000_000))
            writer.write(torque, k * 1_000_000, jsc.encode(k * 1_000_000, ['motor_joint'], effort=[0.1]))
    return tmp_path / 'wrong', None, 'has type rosgraph_msgs/msg/Clock, expected sensor_msgs/msg/JointState'


BROKEN = [truncated, corrupted, damaged_footer, bytes_appended, not_mcap, missing_metadata, malformed_yaml,
          metadata_missing_key, metadata_lists_a_missing_file]
# Each command, as it is called on a bag (plot/replay get an output outside the bag).
COMMANDS = {
    'info': lambda bag, out: ['info', bag],
    'replay': lambda bag, out: ['replay', bag, '--output', out / 'replayed'],
    'plot': lambda bag, out: ['plot', bag, '--output', out / 'plots'],
    'play': lambda bag, out: ['play', bag, '--start-delay', '0'],
}


def _assert_one_line_error(code, out, err, command, bag, file_name, words):
    assert code != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert 'Traceback' not in err
    assert lines[0].startswith(f'rukf-bag {command}: ')
    named = str(bag / file_name) if file_name else str(bag)
    assert named in lines[0], lines[0]
    assert words in lines[0], lines[0]


CASES = ([(command, make) for command in sorted(COMMANDS) for make in BROKEN]
         + [('replay', no_needed_topics), ('replay', wrong_type), ('plot', no_needed_topics),
            ('plot', wrong_type)])
# info and play take any topic of any type: for them the last two bags are not bad input.
WORDS = {('plot', no_needed_topics): 'nothing to plot'}


@pytest.mark.parametrize('command, make', CASES, ids=[f'{c}-{m.__name__}' for c, m in CASES])
def test_every_command_rejects_bad_input_with_one_line(tmp_path, capsys, command, make):
    bag, file_name, words = make(tmp_path)
    words = WORDS.get((command, make), words)
    before = digest(bag)
    code, out, err = run_cli(capsys, *COMMANDS[command](bag, tmp_path / 'out'))
    _assert_one_line_error(code, out, err, command, bag, file_name, words)
    assert digest(bag) == before
    assert not (tmp_path / 'out').exists()


def test_play_of_a_clock_only_bag_says_there_is_nothing_to_play(tmp_path, capsys):
    bag, _, _ = no_needed_topics(tmp_path)
    code, out, err = run_cli(capsys, 'play', bag, '--start-delay', '0')
    _assert_one_line_error(code, out, err, 'play', bag, None, 'no topic left to play')


def test_lock_step_play_needs_the_encoder_topic(tmp_path, capsys):
    bag, _, _ = no_needed_topics(tmp_path)
    code, out, err = run_cli(capsys, 'play', bag, '--lock-step', '--start-delay', '0')
    _assert_one_line_error(code, out, err, 'play', bag, None, 'no topic /motor/encoder')


def test_the_installed_console_script_prints_one_line_too(tmp_path):
    bag, file_name, words = truncated(tmp_path)
    before = digest(bag)
    done = subprocess.run([sys.executable, '-m', 'rukf_ros.bag_tools.cli', 'replay', str(bag), '-o',
                           str(tmp_path / 'r')], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.count('\n') == 1 and 'Traceback' not in done.stderr
    assert done.stderr.startswith(f'rukf-bag replay: {bag / file_name}: truncated')
    assert digest(bag) == before


def test_recover_on_a_non_bag_is_one_line_and_changes_nothing(tmp_path, capsys):
    (tmp_path / 'x').mkdir()
    (tmp_path / 'x' / 'a.mcap').write_bytes(b'nope nope nope')
    before = digest(tmp_path / 'x')
    code, out, err = run_cli(capsys, 'recover', tmp_path / 'x')
    _assert_one_line_error(code, out, err, 'recover', tmp_path / 'x', 'a.mcap', 'not an MCAP file')
    assert digest(tmp_path / 'x') == before


# --- good input ----------------------------------------------------------------------------------

def test_info_lists_topics_counts_and_rates(tmp_path, capsys):
    write_run(tmp_path / 'bag', samples=500, dt_ns=2_000_000)
    code, out, err = run_cli(capsys, 'info', tmp_path / 'bag')
    assert code == 0, err
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.startswith('  /')}
    assert set(rows) == {'/clock', '/motor/encoder', '/motor/torque_command', '/rukf/state_estimate',
                         '/rukf/friction_parameters'}
    for row in rows.values():
        assert row[2] == '500'
        assert float(row[3]) == pytest.approx(500.0, rel=1e-3)   # 2 ms apart
    assert 'duration:   0.998 s' in out


def _closed_loop_like_bag(path, samples=300):
    """Encoder, torque and estimates where the estimates come from FrictionEstimator run directly,
    pairing sample k with the command stamped k-1 (what the node does) - an independent loop. The paper's
    RUKF: these synthetic angles fit the model too poorly for the iterated filter's start check (it resets)."""
    config = FrictionEstimatorConfig(estimator='rukf')
    estimator = FrictionEstimator(config)
    rng = np.random.default_rng(3)
    torque = 0.6 * np.sin(np.arange(samples) * 2e-2) + 0.05 * rng.standard_normal(samples)
    angle = np.cumsum(np.cumsum(torque)) * 1e-4
    quantum = 2 * math.pi / 4096
    angle = np.round(angle / quantum) * quantum
    with BagWriter(path) as writer:
        enc = writer.add_topic('/motor/encoder', JOINT_STATE, [md.qos_profile(depth=100)])
        cmd = writer.add_topic('/motor/torque_command', JOINT_STATE, [md.qos_profile(depth=100)])
        est = writer.add_topic('/rukf/state_estimate', JOINT_STATE, [md.qos_profile(depth=100)])
        par = writer.add_topic('/rukf/friction_parameters', JOINT_STATE, [md.qos_profile(depth=100)])
        expected = []
        late = None   # a command the recorder received only after the next sample
        for k in range(samples):
            stamp = 5_000_000_000 + k * 1_000_000
            writer.write(enc, stamp, jsc.encode(stamp, ['motor_joint'], [angle[k]]))
            if late is not None:
                writer.write(cmd, stamp + 1, late)
                late = None
            e = estimator.step(k * 1e-3, angle[k], torque[k - 1] if k else 0.0)
            expected.append(e)
            writer.write(est, stamp + 10, jsc.encode(stamp, ['motor_joint', 'motor_joint_std'],
                                                     [e.theta, e.theta_std], [e.omega, e.omega_std],
                                                     [e.friction_torque, e.friction_std]))
            writer.write(par, stamp + 10, jsc.encode(stamp, ALPHA_NAMES, [*e.alpha, *e.alpha_std]))
            command = jsc.encode(stamp, ['motor_joint'], effort=[torque[k]])
            if k % 2:
                writer.write(cmd, stamp + 20, command)
            else:
                late = command
    return expected


def test_replay_reproduces_an_independent_estimator_loop_and_says_so(tmp_path, capsys):
    expected = _closed_loop_like_bag(tmp_path / 'run')
    before = digest(tmp_path / 'run')
    code, out, err = run_cli(capsys, 'replay', tmp_path / 'run', '-o', tmp_path / 'new', '--estimator', 'rukf')
    assert code == 0, err
    assert digest(tmp_path / 'run') == before
    table = {line.split()[0]: line.split() for line in out.splitlines() if line.startswith('    ')}
    for quantity in ('theta', 'omega', 'friction_torque', 'alpha0', 'alpha1', 'alpha2'):
        matched, rms, worst = int(table[quantity][1]), float(table[quantity][2]), float(table[quantity][3])
        assert matched == len(expected)
        assert worst <= 1e-12 and rms <= 1e-12
    assert 'without the command of the previous stamp: 0' in out
    new = BagReader(tmp_path / 'new').joint_states(['/rukf/state_estimate', '/rukf/friction_parameters',
                                                     '/motor/encoder'])
    np.testing.assert_array_equal(new['/rukf/state_estimate'].stamp_ns, new['/motor/encoder'].stamp_ns)
    np.testing.assert_allclose(new['/rukf/state_estimate'].column('velocity', 'motor_joint'),
                               [e.omega for e in expected], rtol=0, atol=1e-12)
    np.testing.assert_allclose(new['/rukf/friction_parameters'].position[:, :3],
                               [e.alpha for e in expected], rtol=0, atol=1e-12)
    assert {t.name for t in BagReader(tmp_path / 'new').topics} == {
        '/motor/encoder', '/motor/torque_command', '/rukf/state_estimate', '/rukf/friction_parameters'}


def test_replay_with_other_settings_reports_a_difference(tmp_path, capsys):
    _closed_loop_like_bag(tmp_path / 'run', samples=200)
    code, out, err = run_cli(capsys, 'replay', tmp_path / 'run', '-o', tmp_path / 'ukf', '--estimator', 'ukf')
    assert code == 0, err
    table = {line.split()[0]: line.split() for line in out.splitlines() if line.startswith('    ')}
    assert float(table['alpha0'][3]) > 1e-6
    code, out, err = run_cli(capsys, 'replay', tmp_path / 'run', '-o', tmp_path / 'ukf')
    assert code == 2 and 'exists already' in err


def test_replay_reads_a_ros_parameter_file(tmp_path, capsys):
    _closed_loop_like_bag(tmp_path / 'run', samples=100)
    params = Path(__file__).resolve().parents[1] / 'config' / 'rukf_estimator.yaml'
    code, out, err = run_cli(capsys, 'replay', tmp_path / 'run', '-o', tmp_path / 'new', '--config', params,
                             '--estimator', 'rukf')
    assert code == 0, err
    table = {line.split()[0]: line.split() for line in out.splitlines() if line.startswith('    ')}
    assert float(table['theta'][3]) <= 1e-12   # the file repeats the defaults the bag was made with
    bad = tmp_path / 'bad.yaml'
    bad.write_text('rukf_estimator:\n  ros__parameters:\n    horizon: 0\n')
    code, out, err = run_cli(capsys, 'replay', tmp_path / 'run', '-o', tmp_path / 'new2', '--config', bad)
    assert code == 2 and f'{bad}: invalid estimator settings: horizon' in err


def test_plot_writes_the_three_figures_beside_the_bag(tmp_path, capsys):
    _closed_loop_like_bag(tmp_path / 'run', samples=100)
    before = digest(tmp_path / 'run')
    code, out, err = run_cli(capsys, 'plot', tmp_path / 'run')
    assert code == 0, err
    written = [Path(line) for line in out.split()]
    assert [p.name for p in written] == ['tracking.png', 'parameters.png', 'friction.png']
    for path in written:
        assert path.parent == tmp_path / 'run_plots'
        assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    assert digest(tmp_path / 'run') == before
    code, out, err = run_cli(capsys, 'plot', tmp_path / 'run', '-o', tmp_path / 'run' / 'inside')
    assert code == 2 and 'must not go into the input bag' in err


# --- hazardous paths: FIFOs, symlink loops, an input inside the output ----------------------------------

class _FifoGuard:
    """Opens ``fifo`` for writing (and closes it, so a reader blocked on it sees EOF) if the command under
    test has not returned after ``patience`` seconds: a command that waits on a FIFO fails the test instead
    of hanging it. ``unblocked`` says whether that was needed."""

    def __init__(self, fifo, patience=30.0):
        import threading
        self.fifo, self.patience, self.unblocked = fifo, patience, False
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)

    def _watch(self):
        if self._done.wait(self.patience):
            return
        while not self._done.is_set():
            try:
                fd = os.open(self.fifo, os.O_WRONLY | os.O_NONBLOCK)
            except OSError:      # no reader yet
                self._done.wait(0.05)
                continue
            self.unblocked = True
            os.close(fd)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join()


def _fifo_as(name):
    def make(tmp_path):
        bag = _good(tmp_path)
        (bag / name).unlink()
        os.mkfifo(bag / name)
        return bag, name, 'is a FIFO, not a regular file'
    make.__name__ = f'fifo_{name.split(".")[0]}'
    return make


def _loop_as(name):
    def make(tmp_path):
        bag = _good(tmp_path)
        (bag / name).unlink()
        os.symlink(name, bag / name)          # points at itself
        return bag, name, 'is a symlink loop'
    make.__name__ = f'loop_{name.split(".")[0]}'
    return make


def loop_bag(tmp_path):
    os.symlink('loop', tmp_path / 'loop')
    return tmp_path / 'loop', None, 'is a symlink loop'


HAZARDS = [_fifo_as('good_0.mcap'), _fifo_as('metadata.yaml'), _loop_as('good_0.mcap'),
           _loop_as('metadata.yaml'), loop_bag]
HAZARD_COMMANDS = dict(COMMANDS, recover=lambda bag, out: ['recover', bag])
HAZARD_CASES = [(command, make) for command in sorted(HAZARD_COMMANDS) for make in HAZARDS]


def _state(bag):
    """What a hazard bag holds, without opening a FIFO: names, kinds, link targets and regular files' hashes."""
    entries = {}
    for path in sorted(Path(bag).iterdir()) if os.path.isdir(bag) else []:
        if path.is_symlink():
            entries[path.name] = ('link', os.readlink(path))
        elif path.is_fifo():
            entries[path.name] = ('fifo',)
        else:
            entries[path.name] = ('file', hashlib.sha256(path.read_bytes()).hexdigest())
    return entries


@pytest.mark.parametrize('command, make', HAZARD_CASES, ids=[f'{c}-{m.__name__}' for c, m in HAZARD_CASES])
def test_fifos_and_symlink_loops_are_refused_at_once_with_one_line(tmp_path, capsys, command, make):
    bag, file_name, words = make(tmp_path)
    before = _state(bag)
    fifos = [p for p in Path(bag).iterdir() if p.is_fifo()] if os.path.isdir(bag) else []
    with _FifoGuard(fifos[0] if fifos else tmp_path / 'no-fifo') as guard:
        code, out, err = run_cli(capsys, *HAZARD_COMMANDS[command](bag, tmp_path / 'out'))
    assert not guard.unblocked, f'{command} waited on the FIFO until the test opened it'
    _assert_one_line_error(code, out, err, command, bag, file_name, words)
    assert code == 2
    assert _state(bag) == before
    assert not (tmp_path / 'out').exists()


def test_replay_never_replaces_an_output_that_holds_its_input(tmp_path, capsys):
    outer = tmp_path / 'outer'
    write_run(outer, samples=50)                       # a bag, so --overwrite would replace it
    _closed_loop_like_bag(outer / 'inner', samples=50)
    os.symlink(outer, tmp_path / 'link')
    before = digest(outer)
    for output in (outer, tmp_path / 'link', outer / 'inner' / '..'):
        code, out, err = run_cli(capsys, 'replay', outer / 'inner', '-o', output, '--overwrite')
        assert code == 2, (output, out)
        assert err.count('\n') == 1 and 'Traceback' not in err
        assert 'must not be the input bag, hold it or lie inside it' in err, err
        assert digest(outer) == before
    code, out, err = run_cli(capsys, 'replay', outer / 'inner', '-o', tmp_path / 'loop_out')
    assert code == 0, err      # an unrelated output still works


def test_replay_output_that_is_a_symlink_loop_is_one_line(tmp_path, capsys):
    _closed_loop_like_bag(tmp_path / 'run', samples=50)
    os.symlink('loop', tmp_path / 'loop')
    before = digest(tmp_path / 'run')
    code, out, err = run_cli(capsys, 'replay', tmp_path / 'run', '-o', tmp_path / 'loop', '--overwrite')
    _assert_one_line_error(code, out, err, 'replay', tmp_path, 'loop', 'is a symlink loop')
    assert digest(tmp_path / 'run') == before


@pytest.mark.parametrize('where', ['bag', 'file'])
def test_info_reports_a_message_count_that_disagrees_with_the_files(tmp_path, capsys, where):
    write_run(tmp_path / 'bag', samples=100)
    path = tmp_path / 'bag' / 'metadata.yaml'
    document = yaml.safe_load(path.read_text())
    info = document['rosbag2_bagfile_information']
    if where == 'bag':
        info['message_count'] = 999_999
    else:
        info['files'][0]['message_count'] = 999_999
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    code, out, err = run_cli(capsys, 'info', tmp_path / 'bag')
    assert code == 1, out
    problems = [line for line in out.splitlines() if line.startswith('problem: ')]
    assert len(problems) == 1, out
    assert f'500 messages in the file{"s" if where == "bag" else ""}, 999999 in metadata.yaml' in problems[0]
    assert ('bag_0.mcap' in problems[0]) == (where == 'file')


def test_the_cli_module_loads_without_numpy():
    """Building the parser must not import the numerical core: every command, --help included, would wait for
    numpy first (the --true-alpha default, the motor's, once cost that)."""
    probe = 'import sys, rukf_ros.bag_tools.cli as cli; cli.build_parser(); print("numpy" in sys.modules)'
    done = subprocess.run([sys.executable, '-c', probe], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout.strip() == 'False', done.stderr
