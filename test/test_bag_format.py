"""The bag format: type hashes, metadata.yaml v9, and interoperability of what BagWriter writes with two
independent readers (rosbags; mcap + mcap-ros2-support). The message codec is checked in test_cdr.py."""
import math

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader

from rukf_ros.bag import metadata as md
from rukf_ros.bag.reader import BagReader
from rukf_ros.bag.synthetic import write_run
from rukf_ros.bag.types import JOINT_STATE, deserialize, type_hash, typestore
from rukf_ros.bag.writer import BagWriter
from rukf_ros.cdr import joint_state as jsc


def test_type_hashes_equal_what_live_jazzy_endpoints_advertise():
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('hash_probe', context=context)
        for cls, name in ((JointState, 'sensor_msgs/msg/JointState'), (Clock, 'rosgraph_msgs/msg/Clock'),
                          (DiagnosticArray, 'diagnostic_msgs/msg/DiagnosticArray')):
            topic = '/hash_probe_' + cls.__name__.lower()
            node.create_publisher(cls, topic, 10)
            (info,) = node.get_publishers_info_by_topic(topic)
            assert info.topic_type == name
            assert type_hash(name) == f'RIHS01_{info.topic_type_hash.value.hex()}'
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_written_metadata_passes_jazzy_v9_checks(tmp_path):
    counts = write_run(tmp_path / 'bag', samples=50)
    document = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    assert md.validate(document) == []
    info = document['rosbag2_bagfile_information']
    assert info['version'] == 9 and info['storage_identifier'] == 'mcap'
    assert info['message_count'] == sum(counts.values())
    for entry in info['topics_with_message_count']:
        meta = entry['topic_metadata']
        assert isinstance(meta['offered_qos_profiles'], list) and meta['offered_qos_profiles']
        assert meta['type_description_hash'] == type_hash(meta['type'])
        assert entry['message_count'] == counts[meta['name']]


@pytest.mark.parametrize('breakage, words', [
    (lambda i: i.pop('ros_distro'), "missing key 'ros_distro'"),
    (lambda i: i.pop('files'), "missing key 'files'"),
    (lambda i: i.__setitem__('version', 8), 'version is 8'),
    (lambda i: i['topics_with_message_count'][0]['topic_metadata'].__setitem__(
        'offered_qos_profiles', '- history: 1'), 'is not a list'),
    (lambda i: i['topics_with_message_count'][0]['topic_metadata'].pop('type_description_hash'),
     'type_description_hash is missing'),
    (lambda i: i['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles'][0].__setitem__(
        'reliability', 1), 'reliability is 1'),
    (lambda i: i['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles'][0].pop(
        'deadline'), "lacks 'deadline'"),
    (lambda i: i.__setitem__('message_count', -3), 'message_count is not an unsigned integer'),
])
def test_validation_rejects_what_jazzy_would_reject(tmp_path, breakage, words):
    write_run(tmp_path / 'bag', samples=5)
    document = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    breakage(document['rosbag2_bagfile_information'])
    problems = md.validate(document)
    assert any(words in p for p in problems), problems


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_rosbags_reads_every_message_back(tmp_path, compression):
    counts = write_run(tmp_path / 'bag', samples=300, compression=compression, chunk_size=4096)
    with RosbagsReader(tmp_path / 'bag') as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == counts
        for c in reader.connections:
            assert c.digest == type_hash(c.msgtype)
            assert c.ext.offered_qos_profiles[0].reliability.name == 'RELIABLE'
        seen = {}
        for connection, timestamp, data in reader.messages():
            message = deserialize(data, connection.msgtype)
            seen[connection.topic] = seen.get(connection.topic, 0) + 1
            if connection.topic == '/motor/encoder':
                t = timestamp * 1e-9
                assert message.position[0] == pytest.approx(0.5 * math.sin(2 * math.pi * t), abs=1e-12)
    assert seen == counts


@pytest.mark.parametrize('compression', ['zstd', 'lz4'])
def test_mcap_reader_decodes_every_message_with_ros2_support(tmp_path, compression):
    counts = write_run(tmp_path / 'bag', samples=200, compression=compression, chunk_size=4096)
    (mcap_file,) = (tmp_path / 'bag').glob('*.mcap')
    seen = {}
    with open(mcap_file, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == sum(counts.values())
        assert reader.get_header().profile == 'ros2'
        for schema, channel, _message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == 'ros2msg' and channel.message_encoding == 'cdr'
            assert channel.metadata['topic_type_hash'] == type_hash(schema.name)
            assert isinstance(yaml.safe_load(channel.metadata['offered_qos_profiles']), list)
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == '/motor/torque_command':
                t = decoded.header.stamp.sec + decoded.header.stamp.nanosec * 1e-9
                assert decoded.effort[0] == pytest.approx(0.4 * math.cos(2 * math.pi * t), abs=1e-12)
    assert seen == counts


def test_split_by_size_and_duration_gives_a_multi_file_bag_both_readers_accept(tmp_path):
    by_size = write_run(tmp_path / 'size', samples=2000, chunk_size=4096, max_file_size=30_000)
    by_time = write_run(tmp_path / 'time', samples=2000, chunk_size=4096, max_file_duration=0.5)
    for name, counts in (('size', by_size), ('time', by_time)):
        bag = tmp_path / name
        files = sorted(bag.glob('*.mcap'))
        assert len(files) >= 3, files
        meta = md.load(bag)
        assert [f.path for f in meta.files] == [f'{name}_{i}.mcap' for i in range(len(files))]
        assert sum(f.message_count for f in meta.files) == sum(counts.values())
        with RosbagsReader(bag) as reader:
            assert sum(1 for _ in reader.messages()) == sum(counts.values())
        ours = BagReader(bag).joint_states(['/motor/encoder'])['/motor/encoder']
        assert len(ours) == counts['/motor/encoder']
        assert np.all(np.diff(ours.stamp_ns) == 1_000_000)
    for f in md.load(tmp_path / 'time').files[:-1]:
        assert f.duration < 500_000_000


def test_reader_arrays_match_the_written_values(tmp_path):
    write_run(tmp_path / 'bag', samples=400)
    series = BagReader(tmp_path / 'bag').joint_states(['/motor/encoder', '/rukf/state_estimate'])
    encoder, estimate = series['/motor/encoder'], series['/rukf/state_estimate']
    t = np.arange(400) * 1e-3
    np.testing.assert_allclose(encoder.position[:, 0], 0.5 * np.sin(2 * np.pi * t), atol=1e-12)
    np.testing.assert_array_equal(estimate.stamp_ns, encoder.stamp_ns)
    assert estimate.name == ('motor_joint', 'motor_joint_std')
    np.testing.assert_allclose(estimate.column('position', 'motor_joint_std'), 1e-3)


def test_writer_refuses_an_existing_bag_and_bad_settings(tmp_path):
    write_run(tmp_path / 'bag', samples=3)
    with pytest.raises(ValueError, match='exists already'):
        BagWriter(tmp_path / 'bag')
    with pytest.raises(ValueError, match='compression'):
        BagWriter(tmp_path / 'other', compression='gzip')
    with pytest.raises(ValueError, match='not in the Jazzy typestore'):
        with BagWriter(tmp_path / 'third') as writer:
            writer.add_topic('/x', 'my_pkg/msg/Unknown')


# --- the reader's checks accept what other writers write ----------------------------------------------

def _encoder_messages(n):
    return [(k * 1_000_000, jsc.encode(k * 1_000_000, ['motor_joint'], [0.01 * k])) for k in range(n)]


def test_bags_written_by_rosbags_pass_every_check(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    messages = _encoder_messages(3000)
    writer = Writer(tmp_path / 'bag', version=9, storage_plugin=StoragePlugin.MCAP)
    with writer:
        connection = writer.add_connection('/motor/encoder', JOINT_STATE, typestore=typestore())
        for stamp, data in messages:
            writer.write(connection, stamp, data)
    read = [(t, log, bytes(d)) for t, log, d in BagReader(tmp_path / 'bag').messages()]
    assert read == [('/motor/encoder', stamp, data) for stamp, data in messages]


WRITER_OPTIONS = {
    'defaults': {},
    'no CRCs': dict(enable_crcs=False),
    'no chunking': dict(use_chunking=False),
    'no statistics, no summary offsets': dict(use_statistics=False, use_summary_offsets=False),
    'no repeated schemas or channels': dict(repeat_schemas=False, repeat_channels=False),
    'no indexes': dict(index_types=0),
    'data section CRC': dict(enable_data_crcs=True),
}


@pytest.mark.parametrize('name', sorted(WRITER_OPTIONS))
def test_mcap_files_of_every_writer_layout_pass_every_check(tmp_path, name):
    from mcap.writer import CompressionType, IndexType, Writer

    from rukf_ros.bag.mcap_scan import McapScanner
    options = dict(WRITER_OPTIONS[name])
    if 'index_types' in options:
        options['index_types'] = IndexType.NONE
    messages = _encoder_messages(2000)
    path = tmp_path / 'file.mcap'
    with open(path, 'wb') as stream:
        writer = Writer(stream, chunk_size=4096, compression=CompressionType.LZ4, **options)
        writer.start(profile='ros2', library='test')
        schema = writer.register_schema(name=JOINT_STATE, encoding='ros2msg', data=b'')
        channel = writer.register_channel(topic='/motor/encoder', message_encoding='cdr', schema_id=schema)
        for stamp, data in messages:
            writer.add_message(channel_id=channel, log_time=stamp, data=data, publish_time=stamp)
        writer.add_metadata('rosbag2', {'serialized_metadata': 'x'})
        writer.finish()
    scanner = McapScanner(path, strict=True)
    read = [(c.topic, log, bytes(d)) for c, log, _, d in scanner.messages()]
    assert read == [('/motor/encoder', stamp, data) for stamp, data in messages]
    assert scanner.state.complete


def test_writer_takes_a_bad_sender_time_and_refuses_a_bad_log_time(tmp_path):
    # Found by the recorder fuzz: a publish time outside MCAP's unsigned range made mcap raise struct.error
    # inside the recorder, which then stopped recording.
    with BagWriter(tmp_path / 'bag') as writer:
        topic = writer.add_topic('/motor/encoder', JOINT_STATE, [md.qos_profile(depth=10)])
        writer.write(topic, 5, jsc.encode(5, ['motor_joint'], [0.1]), publish_time_ns=-1)
        with pytest.raises(ValueError, match='outside the MCAP time range'):
            writer.write(topic, -1, jsc.encode(6, ['motor_joint'], [0.2]))
        writer.write(topic, 7, jsc.encode(7, ['motor_joint'], [0.3]), publish_time_ns=1 << 64)
    with open(tmp_path / 'bag' / 'bag_0.mcap', 'rb') as stream:
        times = [(m.log_time, m.publish_time) for _, _, m in make_reader(stream).iter_messages()]
    assert times == [(5, 5), (7, 7)]


@pytest.mark.parametrize('compression', ['none', 'zstd'])
def test_message_records_written_out_give_the_mcap_librarys_bytes(tmp_path, monkeypatch, compression):
    """The writer's own Message record path (_ChunkAppender) against the mcap library's add_message: the same
    messages (three topics, log times out of order, chunks that fill up, a flush in between) give the same files,
    byte for byte."""
    from rukf_ros.bag import writer as bag_writer
    rng = np.random.default_rng(4)
    messages = [(int(rng.integers(0, 3)), int(1_000_000 * k + rng.integers(-3_000_000, 3_000_000) + 5_000_000),
                 rng.bytes(int(rng.integers(12, 200))), None if k % 7 else 17) for k in range(3000)]

    def write(path, library):
        if library:
            monkeypatch.setenv(bag_writer.LIBRARY_PATH_VARIABLE, 'mcap')
        else:
            monkeypatch.delenv(bag_writer.LIBRARY_PATH_VARIABLE, raising=False)
        writer = BagWriter(path, compression=compression, chunk_size=4096, flush_interval=0, fsync=False)
        assert (writer._appender is None) == library
        ids = [writer.add_topic(f'/t{i}', 'sensor_msgs/msg/JointState', []) for i in range(3)]
        for n, (topic, log_time, data, publish_time) in enumerate(messages):
            writer.write(ids[topic], log_time, data, publish_time)
            if n == 1500:
                writer.flush()
        writer.close()
        (mcap_file,) = path.glob('*.mcap')
        return mcap_file.read_bytes()

    ours, library = write(tmp_path / 'ours' / 'bag', False), write(tmp_path / 'library' / 'bag', True)
    assert len(ours) > 100_000 or compression != 'none'
    assert ours == library
