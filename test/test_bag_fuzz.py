"""Property-based fuzzing of the bag tools with generated corruptions of a small closed bag: truncation
anywhere, zeroed and flipped stretches, damaged footer, summary and metadata.yaml, bytes appended, one or
two of them at once.

Properties, with the ``mcap`` and ``rosbags`` readers as the truth:

* ``rukf-bag info`` and ``replay`` either succeed on a bag that both independent readers read exactly as
  the original, or fail with one line naming a file of the bag and exit status 2; never a traceback, and
  the input is unchanged;
* ``rukf-bag recover`` salvages every intact chunk (its bytes unchanged, its channels defined by an intact
  chunk or an intact summary), invents nothing, and what it writes opens in both readers with the same
  messages and passes ``info``. It refuses (one line, exit 2, nothing changed) only a file with nothing to
  salvage.

Seeded and derandomised: the same examples run every time. ``RUKF_BAG_FUZZ_EXAMPLES`` sets how many
(default 40, a few seconds; a nightly run can use thousands).
"""
import contextlib
import hashlib
import io
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from bag_truth import ChunkInfo, chunk_layout, read_with_mcap, read_with_rosbags, summary_start
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from rukf_ros.bag.reader import BagReader
from rukf_ros.bag.synthetic import write_run
from rukf_ros.bag_tools.cli import main

EXAMPLES = int(os.environ.get('RUKF_BAG_FUZZ_EXAMPLES', '40'))
SAMPLES = 40
# the tools fsync what they write: on tmpfs that costs nothing, and the properties do not depend on it
SCRATCH = '/dev/shm' if os.path.isdir('/dev/shm') and os.access('/dev/shm', os.W_OK) else None


@dataclass
class Pristine:
    bag: Path
    mcap: bytes = field(repr=False)
    metadata: bytes = field(repr=False)
    chunks: list[ChunkInfo] = field(repr=False)
    summary_start: int = 0
    messages: list = field(repr=False, default_factory=list)   # (topic, log_time, data) in file order


def _digest(path) -> dict:
    root = Path(path)
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob('*')) if p.is_file()}


@pytest.fixture(scope='module')
def pristine(tmp_path_factory):
    bag = tmp_path_factory.mktemp('fuzz') / 'bag'
    write_run(bag, samples=SAMPLES, chunk_size=1024)
    mcap = bag / 'bag_0.mcap'
    chunks = chunk_layout(mcap)
    assert len(chunks) >= 8 and chunks[0].defines_channels
    assert not any(c.defines_channels for c in chunks[1:])   # the oracle below relies on it
    messages = read_with_mcap(bag)
    assert sorted(read_with_rosbags(bag)) == sorted(messages) and len(messages) == 5 * SAMPLES
    return Pristine(bag, mcap.read_bytes(), (bag / 'metadata.yaml').read_bytes(), chunks, summary_start(mcap),
                    messages)


def _corruption(size: int, summary: int):
    footer = size - 8 - 29
    anywhere = st.integers(0, size - 1)
    return st.one_of(
        st.tuples(st.just('truncate'), anywhere),
        st.tuples(st.just('zero'), anywhere, st.integers(1, 3000)),
        st.tuples(st.just('flip'), anywhere, st.integers(1, 64), st.integers(1, 255)),
        st.tuples(st.just('flip'), st.integers(footer, size - 1), st.integers(1, 4), st.integers(1, 255)),
        st.tuples(st.just('flip'), st.integers(summary, footer - 1), st.integers(1, 8), st.integers(1, 255)),
        st.tuples(st.just('append'), st.binary(min_size=1, max_size=300)),
        st.tuples(st.just('metadata'), st.sampled_from(['truncate', 'flip', 'drop_line', 'append']),
                  st.integers(0, 10 ** 6), st.integers(1, 255)),
    )


@st.composite
def damage_plans(draw, size: int, summary: int):
    return draw(st.lists(_corruption(size, summary), min_size=1, max_size=2))


def _apply(plan, mcap: bytearray, metadata: bytearray):
    for step in plan:
        kind = step[0]
        if kind == 'truncate':
            del mcap[step[1]:]
        elif kind == 'zero':
            start = min(step[1], len(mcap))
            mcap[start:start + step[2]] = bytes(len(mcap[start:start + step[2]]))
        elif kind == 'flip':
            start = min(step[1], len(mcap))
            for i in range(start, min(start + step[2], len(mcap))):
                mcap[i] ^= step[3]
        elif kind == 'append':
            mcap += step[1]
        else:
            _, how, where, value = step
            at = where % max(1, len(metadata))
            if how == 'truncate':
                del metadata[at:]
            elif how == 'flip' and metadata:
                metadata[at] ^= value
            elif how == 'drop_line':
                lines = metadata.split(b'\n')
                del lines[where % len(lines)]
                metadata[:] = b'\n'.join(lines)
            else:
                metadata += bytes([value]) * 3


def _run(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def _assert_one_line(code, err, command, bag):
    assert code == 2, err
    assert err.count('\n') == 1 and 'Traceback' not in err, err
    assert err.startswith(f'rukf-bag {command}: {bag}'), err


def _independent(bag):
    """Both readers' messages (sorted), or None when either refuses the bag."""
    try:
        return sorted(read_with_mcap(bag)), sorted(read_with_rosbags(bag))
    except Exception:   # noqa: BLE001 -- any refusal by an independent reader counts
        return None


def _intact_chunks(original: Pristine, damaged: bytes) -> list[ChunkInfo]:
    """Chunks whose bytes are unchanged and whose channels an intact record still defines."""
    def unchanged(start, stop):
        return stop <= len(damaged) and damaged[start:stop] == original.mcap[start:stop]
    intact = [c for c in original.chunks if unchanged(c.offset, c.offset + c.length)]
    first = original.chunks[0]
    if first in intact or unchanged(original.summary_start, len(original.mcap)):
        return intact
    return []


@settings(max_examples=EXAMPLES, derandomize=True, database=None, deadline=None, print_blob=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_corrupted_bags_fail_cleanly_and_recover_salvages_every_intact_chunk(pristine, data):
    plan = data.draw(damage_plans(len(pristine.mcap), pristine.summary_start), label='plan')
    mcap, metadata = bytearray(pristine.mcap), bytearray(pristine.metadata)
    _apply(plan, mcap, metadata)
    event('damage: ' + ' + '.join(step[0] for step in plan))
    with tempfile.TemporaryDirectory(prefix='rukf_bag_fuzz_', dir=SCRATCH) as tmp:
        bag = Path(tmp) / 'bag'
        bag.mkdir()
        (bag / 'bag_0.mcap').write_bytes(bytes(mcap))
        (bag / 'metadata.yaml').write_bytes(bytes(metadata))
        before = _digest(bag)
        truth = _independent(bag)
        expected = sorted(pristine.messages)

        code, out, err = _run('info', bag)
        event(f'info exit {code}')
        if code in (0, 1):   # 1: readable, but metadata.yaml's counts disagree (reported on stdout)
            assert truth == (expected, expected), f'info accepted what the readers do not read: {out}'
            assert f'messages:   {len(expected)}' in out
            assert code == 0 or 'problem:' in out
        else:
            _assert_one_line(code, err, 'info', bag)
        assert _digest(bag) == before

        code, out, err = _run('replay', bag, '-o', Path(tmp) / 'replayed', '--estimates-only')
        if code == 0:
            assert truth == (expected, expected), f'replay accepted what the readers do not read: {out}'
        else:
            _assert_one_line(code, err, 'replay', bag)
            assert not (Path(tmp) / 'replayed').exists()
        assert _digest(bag) == before

        salvageable = _intact_chunks(pristine, bytes(mcap))
        code, out, err = _run('recover', bag)
        event(f'recover exit {code}' + (', rewritten' if 'rewritten' in out else ''))
        if code != 0:
            _assert_one_line(code, err, 'recover', bag)
            assert _digest(bag) == before
            assert not salvageable, f'recover refused a file with intact chunks: {err}'
            return
        assert 'Traceback' not in err
        ours = [(t, log, bytes(d)) for t, log, d in BagReader(bag).messages()]
        salvaged = set(ours)
        for chunk in salvageable:
            missing = [m for m in chunk.messages if m not in salvaged]
            assert not missing, f'chunk at byte {chunk.offset} is intact but was not salvaged: {out}'
        assert salvaged <= set(pristine.messages) and len(salvaged) == len(ours)   # nothing invented
        order = {m: i for i, m in enumerate(pristine.messages)}
        assert [order[m] for m in ours] == sorted(order[m] for m in ours)   # in the original order
        assert _independent(bag) == (sorted(ours), sorted(ours))
        code, out, err = _run('info', bag)
        assert code == 0, err
        shutil.rmtree(Path(tmp) / 'replayed', ignore_errors=True)
