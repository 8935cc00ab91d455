"""The new bag of ``rukf-bag replay``: inputs copied, each new estimate right after the encoder sample it
answers; written afterwards in this process, or by a second process while the estimator runs.

With a second process (:func:`estimate_and_write`), the estimates go to it through a pipe in batches of
``BATCH`` samples, and it copies the inputs up to the encoder sample it has no decision for yet. The bag
holds the same messages in the same order as when written afterwards in one process.
"""
import multiprocessing
import shutil
import signal
from pathlib import Path

import numpy as np

from rukf_ros.bag.errors import BagError
from rukf_ros.bag.paths import overlaps
from rukf_ros.bag.reader import BagReader
from rukf_ros.bag.types import JOINT_STATE
from rukf_ros.bag.writer import BagWriter
from rukf_ros.cdr import joint_state as jsc

from .estimator_run import ReplayEstimates, ReplaySettings, run_estimator

ALPHA_NAMES = ('alpha0', 'alpha1', 'alpha2', 'alpha0_std', 'alpha1_std', 'alpha2_std')
#: Topics the estimator publishes: replaced by the replay, never copied.
ESTIMATOR_OUTPUTS = ('/rukf/state_estimate', '/rukf/friction_parameters', '/rukf/smoothed_window')


def check_output(reader: BagReader, output, overwrite: bool) -> Path:
    """The output bag's path; replaced first with ``overwrite``. It must neither be the input, hold it (replacing
    it would delete the input) nor lie inside it."""
    output = Path(output)
    if overlaps(output, reader.path):
        raise BagError(output, 'the output bag must not be the input bag, hold it or lie inside it')
    if output.exists() and overwrite:
        if not (output / 'metadata.yaml').is_file():
            raise BagError(output, 'exists and is not a bag; refusing to replace it')
        shutil.rmtree(output)
    return output


class _KnownRows:
    """Estimate rows by encoder index, all known up front."""

    def __init__(self, estimates: ReplayEstimates):
        e = estimates
        table = np.column_stack([e.theta, e.omega, e.friction_torque, e.theta_std, e.omega_std,
                                 e.friction_std, e.alpha.reshape(-1, 3), e.alpha_std.reshape(-1, 3)])
        self._rows = dict(zip(e.encoder_index.tolist(), zip(e.stamp_ns.tolist(), table)))

    def get(self, encoder_index: int):
        """``(stamp_ns, row (12,))`` of the estimate answering that encoder sample, or None."""
        return self._rows.pop(encoder_index, None)


class _StreamedRows:
    """Estimate rows arriving through a pipe from :func:`run_estimator`'s sink; :meth:`get` waits for
    the batch that decides the sample."""

    def __init__(self, connection):
        self._connection = connection
        self._decided = 0
        self._rows = {}

    def get(self, encoder_index: int):
        while encoder_index >= self._decided:
            self._decided, index, stamp_ns, table = self._connection.recv()
            self._rows.update(zip(index.tolist(), zip(stamp_ns.tolist(), table)))
        return self._rows.pop(encoder_index, None)


def _write_bag(reader: BagReader, output: Path, rows, settings: ReplaySettings, copy_inputs: bool):
    skip = set(ESTIMATOR_OUTPUTS) | {settings.estimate_topic, settings.parameters_topic}
    estimate_names = [settings.joint, f'{settings.joint}_std']
    with BagWriter(output, custom_data={'replayed_from': str(reader.path)}) as writer:
        ids = {}
        for record in reader.topics:
            if record.name in skip or (not copy_inputs and record.name != settings.encoder_topic):
                continue
            ids[record.name] = writer.add_topic(record.name, record.type, record.offered_qos_profiles,
                                                type_hash=record.type_description_hash or None)
        qos = (reader.metadata.topic(settings.estimate_topic) or reader.metadata.topic(settings.encoder_topic))
        profiles = qos.offered_qos_profiles if qos else ()
        estimate_id = writer.add_topic(settings.estimate_topic, JOINT_STATE, profiles)
        params_id = writer.add_topic(settings.parameters_topic, JOINT_STATE, profiles)
        encode = jsc.encode
        encoder_topic = settings.encoder_topic
        encoder_index = 0
        for topic, log_time, data in reader.messages(list(ids)):
            writer.write(ids[topic], log_time, data)
            if topic != encoder_topic:
                continue
            found = rows.get(encoder_index)
            encoder_index += 1
            if found is None:
                continue
            stamp, r = found
            writer.write(estimate_id, log_time, encode(stamp, estimate_names, (r[0], r[3]), (r[1], r[4]),
                                                       (r[2], r[5])))
            writer.write(params_id, log_time, encode(stamp, ALPHA_NAMES, r[6:12]))
    return output


def write_replay_bag(reader: BagReader, output, estimates: ReplayEstimates, settings: ReplaySettings,
                     *, copy_inputs: bool = True, overwrite: bool = False):
    """The new bag: inputs copied in file order (unless ``copy_inputs`` is False), each new estimate
    written right after the encoder sample it answers."""
    output = check_output(reader, output, overwrite)
    return _write_bag(reader, output, _KnownRows(estimates), settings, copy_inputs)


def _writer_process(bag: str, output: str, settings: ReplaySettings, copy_inputs: bool, connection,
                    parents_end):
    """Body of the (forked) writer process: write the bag from streamed rows, answer ``('done', None)``
    or ``('error', (path, problem))``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C is the parent's: it stops this process
    parents_end.close()   # so that a parent that dies is an EOF here, not a wait for ever
    try:
        _write_bag(BagReader(bag), Path(output), _StreamedRows(connection), settings, copy_inputs)
        connection.send(('done', None))
    except BagError as exc:
        connection.send(('error', (exc.path, exc.problem)))
    except EOFError:
        pass   # the estimator side gave up; it removes the partial bag
    except Exception as exc:   # noqa: BLE001 -- reported as one line by the parent
        connection.send(('error', (output, f'writing failed: {type(exc).__name__}: {exc}')))
    finally:
        connection.close()


def estimate_and_write(reader: BagReader, output: Path, encoder, torque, config, settings, progress,
                        copy_inputs: bool) -> ReplayEstimates:
    """:func:`run_estimator` in this process, the bag written by a second one as the rows come."""
    # fork: the child needs nothing but this module and the bag (and spawn would re-run the caller's
    # main module, which a script without a __main__ guard cannot take)
    context = multiprocessing.get_context('fork')
    ours, theirs = context.Pipe()
    worker = context.Process(target=_writer_process, name='rukf-bag-writer', daemon=True,
                             args=(str(reader.path), str(output), settings, copy_inputs, theirs, ours))
    worker.start()
    theirs.close()
    finished = False
    try:
        broken = []

        def sink(decided, index, stamp_ns, table):
            if not broken:
                try:
                    ours.send((decided, index, stamp_ns, table))
                except OSError as exc:   # the writer died: say so once the estimates are done
                    broken.append(exc)
        estimates = run_estimator(encoder, torque, config, settings, progress, path=reader.path, sink=sink)
        try:
            status, detail = ours.recv()
        except EOFError:
            worker.join()
            raise BagError(output, f'the writer process ended without finishing (exit code {worker.exitcode})') \
                from None
        if status == 'error':
            raise BagError(*detail)
        finished = True
        return estimates
    finally:
        ours.close()
        if not finished:
            worker.terminate()
        worker.join()
        if not finished and output.exists():
            shutil.rmtree(output, ignore_errors=True)
