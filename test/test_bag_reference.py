"""The committed reference run (bags/reference_run, 20 s of the closed loop recorded by the pipeline):
a valid Jazzy v9 bag that both independent readers read completely, holding every closed-loop topic at
1 kHz, whose recorded estimates the offline replay reproduces."""
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader

from rukf_ros.bag import metadata as md
from rukf_ros.bag.reader import BagReader
from rukf_ros.bag_tools.replay import replay
from rukf_ros.bag.types import type_hash
from rukf_ros.estimation.blas_threads import limit_blas_threads

BAGS = Path(__file__).resolve().parents[1] / 'bags'
REFERENCE = BAGS / 'reference_run'
SAMPLES = 20000
DATA_TOPICS = {'/motor/encoder', '/motor/true_state', '/motor/torque_command', '/rukf/state_estimate',
               '/rukf/friction_parameters', '/controller/reference'}
TYPES = {**{t: 'sensor_msgs/msg/JointState' for t in DATA_TOPICS}, '/clock': 'rosgraph_msgs/msg/Clock',
         '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray'}


@pytest.fixture(scope='module')
def meta():
    return md.load(REFERENCE)


def test_metadata_is_jazzy_version_9_with_every_closed_loop_topic(meta):
    assert md.validate(yaml.safe_load((REFERENCE / 'metadata.yaml').read_text())) == []
    assert {t.name: t.type for t in meta.topics} == TYPES
    for topic in meta.topics:
        assert topic.type_description_hash == type_hash(topic.type)
        assert topic.offered_qos_profiles and topic.offered_qos_profiles[0]['reliability'] == 'reliable'
        if topic.name in DATA_TOPICS:
            assert topic.message_count == SAMPLES, topic.name
    clock = meta.topic('/clock').message_count
    assert SAMPLES - 10 <= clock <= SAMPLES    # /clock is sampled (KEEP_LAST 10), not counted
    assert meta.duration == pytest.approx(20e9, rel=1e-3)
    assert sum(p.stat().st_size for p in REFERENCE.glob('*.mcap')) < 8e6


def test_both_independent_readers_read_every_message(meta):
    expected = {t.name: t.message_count for t in meta.topics}
    with RosbagsReader(REFERENCE) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == expected
        assert sum(1 for _ in reader.messages()) == sum(expected.values())
    seen = {}
    (mcap_file,) = REFERENCE.glob('*.mcap')
    with open(mcap_file, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic == '/rukf/friction_parameters' and seen[channel.topic] == SAMPLES:
                assert list(decoded.name) == ['alpha0', 'alpha1', 'alpha2', 'alpha0_std', 'alpha1_std',
                                              'alpha2_std']
    assert seen == expected


def test_every_sample_is_answered_with_its_stamp_and_the_loop_tracked():
    series = BagReader(REFERENCE).joint_states(sorted(DATA_TOPICS))
    stamps = series['/motor/encoder'].stamp_ns
    np.testing.assert_array_equal(np.diff(stamps), 1_000_000)
    for topic in DATA_TOPICS:
        np.testing.assert_array_equal(np.sort(series[topic].stamp_ns), stamps)
    truth = series['/motor/true_state'].column('position', 'motor_joint')
    reference = series['/controller/reference'].column('position', 'motor_joint')
    estimate = series['/rukf/state_estimate'].column('position', 'motor_joint')
    assert np.sqrt(np.mean((truth - reference) ** 2)) < 0.01          # rad: the loop tracks
    assert np.max(np.abs(estimate - truth)) < 0.02                    # the estimator follows the angle
    summary = json.loads((BAGS / 'reference_run_summary.json').read_text())
    assert summary['lost_total'] == 0
    assert summary['tracking_rms'] == pytest.approx(np.sqrt(np.mean((truth - reference) ** 2)), rel=1e-6)


def test_offline_replay_reproduces_the_recorded_estimates(tmp_path):
    # One BLAS thread, as the rukf-bag command line has: threads on 5x5 matrices cost 10x the time.
    limit_blas_threads(1)
    report = replay(REFERENCE, tmp_path / 'replayed', copy_inputs=False)
    assert report.estimates.torque_unmatched == 0 and report.estimates.resets == 0
    assert len(report.differences) == 6
    for difference in report.differences:
        assert difference.matched == SAMPLES
        assert difference.max_abs <= 1e-9 * max(1.0, difference.recorded_rms), difference
