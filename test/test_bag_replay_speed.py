"""``rukf-bag replay`` with the bag written by a second process (``parallel=True``) against the same
replay written afterwards in one process: the same messages, byte for byte, in the same order, also on
a bag with dropped samples, resets and gaps; each new estimate right after the encoder sample it
answers (checked from the output bag alone)."""
import math
import os

import numpy as np
import pytest

from rukf_ros.bag import metadata as md
from rukf_ros.bag.errors import BagError
from rukf_ros.bag.reader import BagReader
from rukf_ros.bag.synthetic import CLOCK_QOS, DATA_QOS
from rukf_ros.bag.types import CLOCK, JOINT_STATE
from rukf_ros.bag.writer import BagWriter
from rukf_ros.bag_tools import replay_writer
from rukf_ros.bag_tools.replay import replay
from rukf_ros.cdr import encode_clock
from rukf_ros.cdr import joint_state as jsc

ENCODER, TORQUE = '/motor/encoder', '/motor/torque_command'
ESTIMATE, PARAMS = '/rukf/state_estimate', '/rukf/friction_parameters'


def irregular_run(path, samples=3000):
    """Encoder stamps with a duplicate, a small and a large step back, a NaN angle, a gap past max_gap
    (30 s), torque commands that are missing or NaN for some samples; messages in receive order."""
    stamps = list(np.arange(samples, dtype=np.int64) * 1_000_000)
    stamps[500] = stamps[499]                        # duplicate -> dropped
    stamps[800] = stamps[799] - 50_000_000           # small step back -> dropped
    stamps[1200:] = [s - 900_000_000 for s in stamps[1200:]]   # large step back -> reset
    stamps[2000:] = [s + 40_000_000_000 for s in stamps[2000:]]  # gap -> reset
    with BagWriter(path, chunk_size=4096) as writer:
        clock = writer.add_topic('/clock', CLOCK, [CLOCK_QOS])
        encoder = writer.add_topic(ENCODER, JOINT_STATE, [DATA_QOS])
        torque = writer.add_topic(TORQUE, JOINT_STATE, [DATA_QOS])
        estimate = writer.add_topic(ESTIMATE, JOINT_STATE, [DATA_QOS])
        for k, t_ns in enumerate(stamps):
            t_ns = int(t_ns)
            angle = math.nan if k == 1500 else 0.5 * math.sin(2 * math.pi * k * 1e-3)
            log = k * 1_000_000
            writer.write(clock, log, encode_clock(log))
            writer.write(encoder, log, jsc.encode(t_ns, ['motor_joint'], [angle]))
            writer.write(estimate, log + 1, jsc.encode(t_ns, ['motor_joint', 'motor_joint_std'],
                                                        [angle, 1e-3], [0.0, 1e-2], [0.1, 1e-2]))
            if k % 97 != 5:   # some samples without their command
                effort = math.nan if k % 389 == 7 else 0.4 * math.cos(2 * math.pi * k * 1e-3)
                writer.write(torque, log + 2, jsc.encode(t_ns, ['motor_joint'], effort=[effort]))
    return path


def messages(bag):
    return [(topic, log, bytes(data)) for topic, log, data in BagReader(bag).messages()]


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    return irregular_run(tmp_path_factory.mktemp('speed') / 'irregular')


@pytest.mark.parametrize('copy_inputs', [True, False])
def test_parallel_writer_gives_the_same_bag(bag, tmp_path, copy_inputs):
    serial = replay(bag, tmp_path / 'serial', copy_inputs=copy_inputs, parallel=False)
    parallel = replay(bag, tmp_path / 'parallel', copy_inputs=copy_inputs, parallel=True)
    e = serial.estimates
    # the path is exercised (the synthetic signal is no motor: the filter also gets lost and re-initialises)
    assert e.reset_causes['time_jump'] == 1 and e.reset_causes['gap'] == 1
    assert sum(e.dropped.values()) >= 3 and e.torque_unmatched > 0
    def text(report, name):
        return report.text().replace(str(tmp_path / name), '<out>')
    assert text(serial, 'serial') == text(parallel, 'parallel')
    ours, theirs = messages(tmp_path / 'serial'), messages(tmp_path / 'parallel')
    assert len(ours) == len(theirs) and ours == theirs
    counts = {t.name: t.message_count for t in md.load(tmp_path / 'parallel').topics}
    assert counts == {t.name: t.message_count for t in md.load(tmp_path / 'serial').topics}
    assert counts[ESTIMATE] == counts[PARAMS] == len(e)


def test_each_estimate_follows_the_sample_it_answers(bag, tmp_path):
    report = replay(bag, tmp_path / 'out', parallel=True)
    out = messages(tmp_path / 'out')
    answered = []
    for k, (topic, log, data) in enumerate(out):
        if topic == ESTIMATE:
            before_topic, before_log, before = out[k - 1]
            assert before_topic == ENCODER and before_log == log
            stamp = jsc.decode(data).stamp_ns
            assert jsc.decode(before).stamp_ns == stamp
            assert out[k + 1][0] == PARAMS and jsc.decode(out[k + 1][2]).stamp_ns == stamp
            answered.append((stamp, jsc.decode(data).position[0]))
    assert [s for s, _ in answered] == report.estimates.stamp_ns.tolist()
    assert np.array_equal([v for _, v in answered], report.estimates.theta)
    # inputs copied in file order, nothing lost
    inputs = [m for m in out if m[0] not in (ESTIMATE, PARAMS)]
    assert inputs == [m for m in messages(bag) if m[0] != ESTIMATE]


def test_parallel_refuses_a_bad_output_before_writing(bag, tmp_path):
    with pytest.raises(BagError, match='must not be the input bag'):
        replay(bag, bag / 'inside', parallel=True)
    (tmp_path / 'notabag').mkdir()
    (tmp_path / 'notabag' / 'keep.txt').write_text('x')
    with pytest.raises(BagError, match='not a bag'):
        replay(bag, tmp_path / 'notabag', parallel=True, overwrite=True)
    assert (tmp_path / 'notabag' / 'keep.txt').read_text() == 'x'
    assert not (bag / 'inside').exists()


def _failing_write(*args, **kwargs):
    raise OSError(28, 'No space left on device')


def _dying_write(reader, output, *args, **kwargs):
    output.mkdir()
    os._exit(3)


@pytest.mark.parametrize('write, problem', [(_failing_write, 'writing failed: OSError: .*No space left'),
                                            (_dying_write, 'writer process ended without finishing '
                                                           r'\(exit code 3\)')])
def test_a_failing_writer_process_is_one_error_and_no_partial_bag(bag, tmp_path, monkeypatch, write, problem):
    monkeypatch.setattr(replay_writer, '_write_bag', write)   # inherited by the forked writer
    with pytest.raises(BagError, match=problem) as caught:
        replay(bag, tmp_path / 'out', parallel=True)
    assert '\n' not in str(caught.value)
    assert not (tmp_path / 'out').exists()
