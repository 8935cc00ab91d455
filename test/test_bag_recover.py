"""Crash durability: a bag cut off anywhere, or whose writer was SIGKILLed, is rebuilt by recover with
at most the unflushed chunk lost, and both independent readers accept the result."""
import io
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
from bag_truth import chunk_layout, read_with_mcap, read_with_rosbags, summary_start
from mcap.data_stream import ReadDataStream
from mcap.exceptions import RecordLengthLimitExceeded
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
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
    from rukf_ros.bag.writer import BagWriter
    from rukf_ros.cdr import joint_state as jsc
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


def test_a_corrupted_chunk_loses_that_chunk_only(tmp_path):
    mcap_file = _unclosed_bag(tmp_path / 'bag', 400)
    data = bytearray(mcap_file.read_bytes())
    chunks, offset = [], 8   # walk the records (opcode u8, length u64) to find the chunks
    while offset + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, offset)
        if opcode == 0x06:
            chunks.append((offset, length))
        offset += 9 + length
    start, length = chunks[len(chunks) // 2]
    # the stamps inside that chunk, read by mcap's own chunk parser
    chunk = Chunk.read(ReadDataStream(io.BytesIO(bytes(data[start + 9:start + 9 + length]))))
    lost = {r.log_time for r in breakup_chunk(chunk, validate_crc=True) if isinstance(r, Message)}
    inside = start + 9 + length - 20     # in the compressed records of the middle chunk
    data[inside:inside + 8] = bytes(8 * [0xAB])
    mcap_file.write_bytes(bytes(data))
    report = recover(tmp_path / 'bag')
    kept = report.topics['/motor/encoder']
    assert 0 < len(lost) and kept == 400 - len(lost)
    series = BagReader(tmp_path / 'bag').joint_states(['/motor/encoder'])['/motor/encoder']
    expected = [k * 1_000_000 for k in range(400) if k * 1_000_000 not in lost]
    np.testing.assert_array_equal(series.stamp_ns, expected)   # the chunks after the damage too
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


# --- damage in closed bags: the footer and summary (what indexed readers trust) and stretches of bytes --

def _closed_bag(path, samples=300, chunk_size=2048):
    write_run(path, samples=samples, chunk_size=chunk_size)
    return path / f'{path.name}_0.mcap'


def _ours(bag):
    return [(topic, log_time, bytes(data)) for topic, log_time, data in BagReader(bag).messages()]


def _xor(offset, mask=0x01):
    def damage(data, footer, summary):
        data[offset(footer, summary)] ^= mask
    return damage


def _footer_length(data, footer, summary):
    data[footer + 1:footer + 9] = b'\xff' * 8


def _appended(data, footer, summary):
    data += b'garbage after the end of the file'


TAIL_DAMAGE = {   # name: (damage(data, footer offset, summary start), words of the error)
    'footer length': (_footer_length, 'damaged footer'),
    'footer opcode': (_xor(lambda f, s: f, 0x80), 'damaged footer'),
    'footer summary start': (_xor(lambda f, s: f + 9 + 1), 'footer'),
    'footer summary offset start': (_xor(lambda f, s: f + 17 + 1), 'footer'),
    'footer summary crc': (_xor(lambda f, s: f + 25), 'summary CRC mismatch'),
    'summary section byte': (_xor(lambda f, s: (f + s) // 2, 0x40), 'summary CRC mismatch'),
    'closing magic': (_xor(lambda f, s: f + 29 + 7), 'no closing magic'),
    'bytes appended': (_appended, 'bytes follow the closing magic'),
}


@pytest.mark.parametrize('name', sorted(TAIL_DAMAGE))
def test_damaged_footer_or_summary_is_refused_then_repaired(tmp_path, capsys, name):
    from rukf_ros.bag_tools.cli import main
    bag = tmp_path / 'bag'
    mcap_file = _closed_bag(bag)
    pristine = _ours(bag)
    data = bytearray(mcap_file.read_bytes())
    footer = len(data) - 8 - 29
    damage, words = TAIL_DAMAGE[name]
    damage(data, footer, summary_start(mcap_file))
    mcap_file.write_bytes(bytes(data))
    for command in ('info', 'replay'):
        assert main([command, str(bag), '-o', str(tmp_path / 'out')] if command == 'replay'
                    else [command, str(bag)]) == 2
        err = capsys.readouterr().err
        assert err.count('\n') == 1 and 'Traceback' not in err, err
        assert f'{mcap_file}: ' in err and words in err and 'rukf-bag recover' in err, err
    assert mcap_file.read_bytes() == data and not (tmp_path / 'out').exists()
    report = recover(bag)
    outcome = report.files[0]
    assert not outcome.complete and outcome.rewritten and outcome.bytes_dropped == 0, report.summary()
    assert _ours(bag) == pristine
    assert read_with_mcap(bag) == pristine and sorted(read_with_rosbags(bag)) == sorted(pristine)
    assert recover(bag).files[0].complete    # and the result is whole


def test_the_damaged_footer_of_the_issue_is_real_damage_for_both_readers(tmp_path):
    bag = tmp_path / 'bag'
    mcap_file = _closed_bag(bag)
    data = bytearray(mcap_file.read_bytes())
    _footer_length(data, len(data) - 8 - 29, 0)
    mcap_file.write_bytes(bytes(data))
    with pytest.raises(RecordLengthLimitExceeded, match='FOOTER'):
        read_with_mcap(bag)
    with pytest.raises(Exception, match='Invalid MCAP footer'):
        read_with_rosbags(bag)
    with pytest.raises(BagError, match='damaged footer'):
        list(BagReader(bag).messages())


@pytest.mark.parametrize('closed', [True, False], ids=['closed', 'unclosed'])
def test_a_zeroed_stretch_loses_only_the_chunks_it_touches(tmp_path, closed):
    bag = tmp_path / 'bag'
    mcap_file = _closed_bag(bag, samples=400)
    layout = chunk_layout(mcap_file)
    data = bytearray(mcap_file.read_bytes())
    if not closed:   # no data-end record, summary or footer: what a killed writer leaves
        data = data[:summary_start(mcap_file) - 13]
    start, stop = len(data) // 2, len(data) // 2 + 3000
    data[start:stop] = bytes(stop - start)
    mcap_file.write_bytes(bytes(data))
    kept = [c for c in layout if c.offset + c.length <= start or c.offset >= stop]
    expected = [item for c in kept for item in c.messages]
    assert len(layout) - len(kept) >= 2 and any(c.offset >= stop for c in kept)
    report = recover(bag)
    assert report.files[0].damaged_ranges == 1 and report.message_count == len(expected), report.summary()
    assert _ours(bag) == expected
    assert sorted(read_with_mcap(bag)) == sorted(expected) == sorted(read_with_rosbags(bag))


def test_channels_of_a_lost_first_chunk_come_from_the_summary(tmp_path):
    bag = tmp_path / 'bag'
    mcap_file = _closed_bag(bag, samples=200)
    layout = chunk_layout(mcap_file)
    assert layout[0].defines_channels and not any(c.defines_channels for c in layout[1:])
    data = bytearray(mcap_file.read_bytes())
    first = layout[0]
    data[first.offset + first.length - 30] ^= 0xFF    # in its compressed records
    mcap_file.write_bytes(bytes(data))
    expected = [item for c in layout[1:] for item in c.messages]
    recover(bag)
    assert _ours(bag) == expected
    assert sorted(read_with_mcap(bag)) == sorted(expected) == sorted(read_with_rosbags(bag))


def test_metadata_whose_qos_disagrees_with_the_file_is_refused_then_rebuilt(tmp_path):
    bag = tmp_path / 'bag'
    _closed_bag(bag)
    pristine = _ours(bag)
    path = bag / 'metadata.yaml'
    document = yaml.safe_load(path.read_text())
    for entry in document['rosbag2_bagfile_information']['topics_with_message_count']:
        if entry['topic_metadata']['name'] == '/motor/encoder':
            entry['topic_metadata']['offered_qos_profiles'] = [md.qos_profile(depth=7)]
    path.write_text(yaml.safe_dump(document))
    assert md.validate(yaml.safe_load(path.read_text())) == []   # valid metadata on its own
    # rosbags matches metadata topics to the file's channels by QoS too: it silently drops the encoder
    assert len(read_with_rosbags(bag)) == len(pristine) - 300
    with pytest.raises(BagError, match='/motor/encoder has other offered QoS profiles'):
        list(BagReader(bag).messages())
    recover(bag)
    assert _ours(bag) == pristine and sorted(read_with_rosbags(bag)) == sorted(pristine)


def _rosbag2_records(mcap_file):
    with open(mcap_file, 'rb') as stream:
        return [m for m in make_reader(stream).iter_metadata() if m.name == 'rosbag2']


def test_recover_writes_the_rosbag2_metadata_record_the_writer_writes_at_close(tmp_path):
    """A killed writer never wrote the record (it goes in at close); rosbag2 reads ros_distro and
    custom_data from it, so the rebuilt file carries it, with what the rebuilt metadata.yaml says."""
    from rukf_ros.bag.writer import BagWriter
    from rukf_ros.cdr import joint_state as jsc
    closed = tmp_path / 'closed'
    write_run(closed, samples=20, custom_data={'recorded_by': 'test'})
    [reference] = _rosbag2_records(closed / 'closed_0.mcap')

    writer = BagWriter(tmp_path / 'bag', chunk_size=1500, flush_interval=0, custom_data={'recorded_by': 'test'})
    topic = writer.add_topic('/motor/encoder', 'sensor_msgs/msg/JointState', [md.qos_profile(depth=100)])
    for k in range(300):
        writer.write(topic, k * 1_000_000, jsc.encode(k * 1_000_000, ['motor_joint'], [k * 1e-3]))
    writer.flush()
    writer._stream.close()   # killed: no summary, no footer, no rosbag2 record
    mcap_file = tmp_path / 'bag' / 'bag_0.mcap'
    assert b'serialized_metadata' not in mcap_file.read_bytes()

    recover(tmp_path / 'bag')
    [record] = _rosbag2_records(mcap_file)
    assert set(record.metadata) == set(reference.metadata)
    stored = yaml.safe_load(record.metadata['serialized_metadata'])
    listed = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert stored == listed
    assert stored['ros_distro'] == 'jazzy' and stored['custom_data'] == {'recorded_by': 'test'}
    assert stored['message_count'] == 300


def test_a_full_disk_fails_one_write_then_closes_the_file_as_it_is(tmp_path):
    """ENOSPC is raised once, as the OSError it is; later writes refuse at once; close() does not fail again
    (the recorder's close after the error was a traceback) and leaves no temporary file; recover, on a disk
    with room, salvages what was flushed."""
    import shutil

    from tmpfs import mounted_tmpfs

    from rukf_ros.bag.writer import BagWriter
    from rukf_ros.cdr import joint_state as jsc
    with mounted_tmpfs('512k') as disk:
        writer = BagWriter(disk / 'bag', chunk_size=4096, flush_interval=0)
        topic = writer.add_topic('/motor/encoder', 'sensor_msgs/msg/JointState', [md.qos_profile(depth=100)])
        rng = np.random.default_rng(0)
        written = 0
        with pytest.raises(OSError) as failure:
            for k in range(10 ** 6):          # incompressible payloads: the disk fills after ~500 kB
                writer.write(topic, k * 1_000_000, jsc.encode(k * 1_000_000, ['motor_joint'],
                                                              rng.standard_normal(16).tolist()))
                written += 1
        assert failure.value.errno == 28 and 'No space left on device' in writer.failure
        with pytest.raises(OSError, match='not written since an error: .*No space left on device'):
            writer.write(topic, 0, b'')
        writer.close()                        # no second error
        assert writer.closed
        assert sorted(p.name for p in (disk / 'bag').iterdir()) == ['bag_0.mcap', 'metadata.yaml']
        shutil.copytree(disk / 'bag', tmp_path / 'bag')
    report = recover(tmp_path / 'bag')
    assert 0 < report.message_count <= written
    assert _both_readers_count(tmp_path / 'bag') == (report.message_count, report.message_count)
