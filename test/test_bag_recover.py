"""Crash durability: a bag cut off anywhere, or whose writer was SIGKILLed, is rebuilt by recover with
at most the unflushed chunk lost, and both independent readers accept the result."""
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader

from rukf_ros.bag import metadata as md
from rukf_ros.bag.errors import BagError
from rukf_ros.bag.reader import BagReader
from rukf_ros.bag.recover import recover
from rukf_ros.bag.synthetic import write_run

WRITER_SCRIPT = textwrap.dedent('''
    import sys, time
    from rukf_ros.bag import metadata as md
    from rukf_ros.cdr import joint_state as jsc
    from rukf_ros.bag.writer import BagWriter
    writer = BagWriter(sys.argv[1], chunk_size=1 << 20, flush_interval=0.1)
    topic = writer.add_topic('/motor/encoder', 'sensor_msgs/msg/JointState', [md.qos_profile(depth=100)])
    seen = writer.flushes
    k = 0
    while True:
        writer.write(topic, k * 1_000_000, jsc.encode(k * 1_000_000, ['motor_joint'], [k * 1e-3]))
        k += 1
        if writer.flushes != seen:   # this write flushed: all k messages are on disk
            seen = writer.flushes
            print('flushed', k, flush=True)
        time.sleep(0.0002)
''')


def _both_readers_count(bag):
    with RosbagsReader(bag) as reader:
        via_rosbags = sum(1 for _ in reader.messages())
    via_mcap = 0
    for path in sorted(bag.glob('*.mcap')):
        with open(path, 'rb') as stream:
            for _ in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                via_mcap += 1
    return via_rosbags, via_mcap


def _unclosed_bag(path, samples):
    """A bag whose writer flushed but never closed (what a kill leaves), with its byte size per flush."""
    from rukf_ros.cdr import joint_state as jsc
    from rukf_ros.bag.writer import BagWriter
    writer = BagWriter(path, chunk_size=1500, flush_interval=0)
    topic = writer.add_topic('/motor/encoder', 'sensor_msgs/msg/JointState', [md.qos_profile(depth=100)])
    for k in range(samples):
        writer.write(topic, k * 1_000_000, jsc.encode(k * 1_000_000, ['motor_joint'], [k * 1e-3]))
    writer.flush()
    writer._stream.close()   # the process dies here: no summary, no footer, metadata still empty
    return path / f'{path.name}_0.mcap'


def test_unclosed_bag_is_refused_then_recovered_completely(tmp_path):
    mcap_file = _unclosed_bag(tmp_path / 'bag', 600)
    with pytest.raises(BagError, match='footer'):
        list(BagReader(tmp_path / 'bag').messages())
    report = recover(tmp_path / 'bag')
    assert report.topics == {'/motor/encoder': 600}
    assert report.files[0].rewritten and report.files[0].bytes_dropped == 0
    assert _both_readers_count(tmp_path / 'bag') == (600, 600)
    assert md.validate(yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())) == []
    series = BagReader(tmp_path / 'bag').joint_states(['/motor/encoder'])['/motor/encoder']
    np.testing.assert_array_equal(series.stamp_ns, np.arange(600) * 1_000_000)
    assert mcap_file.exists()


@pytest.mark.parametrize('cut_fraction', [0.999, 0.9, 0.5, 0.2])
def test_truncation_anywhere_loses_only_the_cut_chunk(tmp_path, cut_fraction):
    mcap_file = _unclosed_bag(tmp_path / 'bag', 800)
    size = mcap_file.stat().st_size
    os.truncate(mcap_file, int(size * cut_fraction))
    report = recover(tmp_path / 'bag')
    kept = report.topics.get('/motor/encoder', 0)
    # chunks of ~1500 bytes hold ~21 messages: what is lost is the cut chunk, not more (a cut in the
    # message indexes after the last chunk loses nothing)
    assert int(800 * cut_fraction) - 2 * 25 <= kept <= 800
    assert kept < 800 or cut_fraction > 0.99
    series = BagReader(tmp_path / 'bag').joint_states(['/motor/encoder'])['/motor/encoder']
    np.testing.assert_array_equal(series.stamp_ns, np.arange(kept) * 1_000_000)   # a clean prefix
    assert _both_readers_count(tmp_path / 'bag') == (kept, kept)


def test_corrupted_chunk_ends_the_salvage_there(tmp_path):
    mcap_file = _unclosed_bag(tmp_path / 'bag', 400)
    data = bytearray(mcap_file.read_bytes())
    chunks, offset = [], 8   # walk the records (opcode u8, length u64) to find the chunks
    while offset + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, offset)
        if opcode == 0x06:
            chunks.append((offset, length))
        offset += 9 + length
    start, length = chunks[len(chunks) // 2]
    inside = start + 9 + length - 20     # in the compressed records of the middle chunk
    data[inside:inside + 8] = bytes(8 * [0xAB])
    mcap_file.write_bytes(bytes(data))
    report = recover(tmp_path / 'bag')
    kept = report.topics['/motor/encoder']
    assert 0 < kept < 400
    assert _both_readers_count(tmp_path / 'bag') == (kept, kept)


def test_recover_rebuilds_a_missing_or_broken_metadata_of_a_closed_bag(tmp_path):
    counts = write_run(tmp_path / 'bag', samples=300)
    original = (tmp_path / 'bag' / 'metadata.yaml').read_text()
    mcap_before = (tmp_path / 'bag' / 'bag_0.mcap').read_bytes()
    (tmp_path / 'bag' / 'metadata.yaml').unlink()
    report = recover(tmp_path / 'bag')
    assert report.topics == counts and report.files[0].complete and not report.files[0].rewritten
    assert (tmp_path / 'bag' / 'bag_0.mcap').read_bytes() == mcap_before   # intact file untouched
    rebuilt = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    assert rebuilt == yaml.safe_load(original)
    (tmp_path / 'bag' / 'metadata.yaml').write_text('rosbag2_bagfile_information: [not, a, map')
    recover(tmp_path / 'bag')
    assert yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text()) == yaml.safe_load(original)


def test_recover_refuses_what_is_not_a_bag_and_changes_nothing(tmp_path):
    with pytest.raises(BagError, match='no .mcap'):
        recover(tmp_path)
    (tmp_path / 'junk.mcap').write_bytes(b'this is not an mcap file at all')
    before = (tmp_path / 'junk.mcap').read_bytes()
    with pytest.raises(BagError, match='not an MCAP file'):
        recover(tmp_path)
    assert (tmp_path / 'junk.mcap').read_bytes() == before
    assert not (tmp_path / 'metadata.yaml').exists()


def test_sigkilled_writer_loses_at_most_the_unflushed_chunk(tmp_path):
    bag = tmp_path / 'killed'
    proc = subprocess.Popen([sys.executable, '-c', WRITER_SCRIPT, str(bag)], stdout=subprocess.PIPE, text=True)
    flushed = []
    deadline = time.monotonic() + 60
    while len(flushed) < 8 and time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith('flushed'):
            flushed.append(int(line.split()[1]))
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    assert len(flushed) == 8, 'the writer did not flush'
    on_disk_at_last_flush = flushed[-1]
    report = recover(bag)
    kept = report.topics['/motor/encoder']
    assert kept >= on_disk_at_last_flush > 0
    series = BagReader(bag).joint_states(['/motor/encoder'])['/motor/encoder']
    np.testing.assert_array_equal(series.stamp_ns, np.arange(kept) * 1_000_000)
    assert _both_readers_count(bag) == (kept, kept)
