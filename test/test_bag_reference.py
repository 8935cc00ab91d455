"""The committed reference run (bags/reference_run, 20 s of the closed loop recorded by the pipeline):
a valid Jazzy v9 bag that both independent readers read completely, holding every closed-loop topic at
1 kHz, whose recorded estimates the offline replay reproduces; and docs/bags.md's figures of it (counts,
size, tracking, final alpha, the replay's output) are the bag's and its summary's."""
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader

from rukf_ros.bag import metadata as md
from rukf_ros.bag.reader import BagReader
from rukf_ros.bag.types import type_hash
from rukf_ros.bag_tools.replay import replay
from rukf_ros.estimation.blas_threads import limit_blas_threads

ROOT = Path(__file__).resolve().parents[1]
BAGS = ROOT / 'bags'
DOC = ROOT / 'docs' / 'bags.md'
#: Where the replay example in docs/bags.md writes (stands for the test's own directory).
DOC_REPLAY_OUTPUT = '/tmp/replayed'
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
    # docs/bags.md shows this output: the same lines, the same table but for rounding-level differences,
    # which it says stay below 1e-12.
    actual = (report.text().replace(str(tmp_path / 'replayed'), DOC_REPLAY_OUTPUT)
              .replace(str(REFERENCE), 'bags/reference_run').splitlines())
    shown = _doc_replay_output()
    assert len(shown) == len(actual)
    head = len(actual) - len(report.differences)
    assert shown[:head] == actual[:head]
    for shown_row, actual_row in zip(shown[head:], actual[head:]):
        shown_cells, actual_cells = shown_row.split(), actual_row.split()
        assert shown_cells[:2] + shown_cells[4:] == actual_cells[:2] + actual_cells[4:]
        assert all(float(cell) < 1e-12 for cell in shown_cells[2:4] + actual_cells[2:4]), (shown_row, actual_row)


def _doc_replay_output():
    text = DOC.read_text()
    command = re.search(r'^\$ rukf-bag replay bags/reference_run -o (\S+).*$', text, re.M)
    assert command and command.group(1) == DOC_REPLAY_OUTPUT, 'the replay example of docs/bags.md changed shape'
    return text[command.end():].split('```')[0].strip('\n').splitlines()


def _agrees(shown: str, value: float) -> bool:
    """``shown`` is ``value`` rounded to the digits it has."""
    digits = len(shown.split('.')[1]) if '.' in shown else 0
    return abs(float(shown) - value) <= 0.5 * 10 ** -digits * (1 + 1e-9)


def _count(text: str) -> int:
    return int(text.replace(' ', ''))


def test_the_docs_figures_of_the_reference_run_are_the_bags(meta):
    text = DOC.read_text()
    section = ' '.join(text[text.index('## `bags/reference_run`'):].split())
    shape = 'the reference-run paragraph of docs/bags.md changed shape: update this test with it'
    held = re.search(r'It holds ([\d ]+) messages in one ([\d.]+) MB `bag_0\.mcap`: ([\d ]+) each of (.+?), and '
                     r'([\d ]+) `/diagnostics`; nothing was lost', section)
    assert held, shape
    total, size, each, named, diagnostics = held.groups()
    assert _count(total) == meta.message_count == meta.stated_message_count
    assert _agrees(size, (REFERENCE / 'bag_0.mcap').stat().st_size / 1e6)
    named = re.findall(r'`(/[^`]+)`', named)
    assert set(named) | {'/diagnostics'} == {t.name for t in meta.topics}
    assert all(meta.topic(topic).message_count == _count(each) for topic in named)
    assert meta.topic('/diagnostics').message_count == _count(diagnostics)

    summary = json.loads((BAGS / 'reference_run_summary.json').read_text())
    assert summary['lost_total'] == 0
    tracking = re.search(r'tracking RMS ([\d.]+) mrad \(max ([\d.]+) mrad\)', section)
    assert tracking, shape
    assert _agrees(tracking.group(1), summary['tracking_rms'] * 1e3)
    assert _agrees(tracking.group(2), summary['tracking_max'] * 1e3)
    alpha = re.search(r'final alpha = \(([^)]*)\) against the true \(([^)]*)\), from \(([^)]*)\)', section)
    assert alpha, shape
    pairs = [pair.split('±') for pair in alpha.group(1).split(',')]
    assert len(pairs) == 3
    for (value, std), final, final_std in zip(pairs, summary['alpha_final'], summary['alpha_final_std']):
        assert _agrees(value.strip(), final) and _agrees(std.strip(), final_std), (value, std, final, final_std)
    for shown, values in ((alpha.group(2), summary['alpha_true']), (alpha.group(3), summary['alpha_initial'])):
        assert all(_agrees(s.strip(), v) for s, v in zip(shown.split(','), values)), (shown, values)

    # "default configs": the estimator and horizon it names are the estimator config's.
    run = re.search(r'\(lock-step, simulated time, (\w+) h = (\d+), default configs\)', section)
    assert run, shape
    config = yaml.safe_load((ROOT / 'config' / 'rukf_estimator.yaml').read_text())['rukf_estimator']['ros__parameters']
    assert (run.group(1), int(run.group(2))) == (config['estimator'], config['horizon'])
