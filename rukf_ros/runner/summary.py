"""The runner's summary: message accounting per topic and subscriber, figures from the nodes' stats lines
and the monitor, the printed report and the verdict.

:func:`summarise` turns the ``RUKF_STATS`` lines of the nodes and the monitor's figures into the summary dict
(``summary.json``, written into the room :class:`SummaryFile` took at the start); :func:`stop_reason` says why a
run ended early; :func:`print_summary` prints it; :func:`succeeded` is the exit code's verdict.
"""
import json
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from rukf_ros.nodes import topics
from rukf_ros.runner.monitor import MONITOR

#: Topics whose every message must reach every subscriber. Every other topic the recorder holds (/clock) is
#: counted too, for the recorder: the bag must hold all that was published.
COUNTED = (topics.ENCODER, topics.TRUE_STATE, topics.TORQUE_COMMAND, topics.STATE_ESTIMATE,
           topics.FRICTION_PARAMETERS, topics.REFERENCE)
#: In the bag, listed, but no loss: status on wall-time timers from each node's start to its end, so some go
#: out before the recorder has found the topic or after it stopped.
NOT_COUNTED = (topics.DIAGNOSTICS,)


#: Bytes taken for summary.json at the start of a run (a summary is ~10 kB).
SUMMARY_RESERVE = 256 * 1024


class SummaryFile:
    """summary.json, written over room taken when the run starts: a disk that fills up during the run (the bag
    grows until it does) cannot stop the summary that says so from being written. Until then the file holds
    ``{"finished": false}`` and blanks (valid JSON: a killed runner leaves a file that says it did not finish)."""

    def __init__(self, path: Path):
        self.path = Path(path)

    @classmethod
    def reserve(cls, path, size: int = SUMMARY_RESERVE) -> 'SummaryFile':
        placeholder = b'{"finished": false}'
        with open(path, 'wb') as stream:
            stream.write(placeholder + b' ' * (size - len(placeholder) - 1) + b'\n')
            stream.flush()
            os.fsync(stream.fileno())
        return cls(path)

    def write(self, summary: dict) -> str | None:
        """Write ``summary`` over the reserved room; returns why it could not be written, else None."""
        text = (json.dumps(dict(summary, finished=True), indent=2, default=str) + '\n').encode()
        try:
            with open(self.path, 'r+b') as stream:
                stream.write(text)
                stream.truncate(len(text))
                stream.flush()
                os.fsync(stream.fileno())
        except OSError as exc:
            return exc.strerror or str(exc)
        return None


def stop_reason(dead: Sequence[str], exit_codes: Mapping[str, int], stats: Mapping[str, Mapping[str, dict]],
                stderr_tails: Mapping[str, list[str]]) -> str | None:
    """Why the run ended before motor_sim finished, in one line (None if it did not): the process that exited
    early, its exit code and the error it reported (an ``error`` in the stats line of a node of that process,
    else its last stderr line; the stats line comes through a pipe, so it is there even when the disk was too
    full for the log). ``stats``: per process, its nodes' stats lines."""
    if not dead:
        return None
    parts = []
    for name in dead:
        errors = [str(s['error']) for s in (stats.get(name) or {}).values() if s.get('error')]
        tail = list(stderr_tails.get(name) or [])
        said = errors[0] if errors else (tail[-1].strip() if tail else 'no error reported')
        parts.append(f'{name} exited early with {exit_codes.get(name)}: {said}')
    return '; '.join(parts)


def summarise(stats: dict[str, dict | None], monitor: dict, exit_codes: dict[str, int],
              wall: float, output: Path, bag_dir: Path | None) -> dict:
    """Message accounting and figures from the nodes' stats lines and the monitor."""
    publisher_of = {}
    published_by: dict[str, dict[str, int]] = {}     # topic -> {node: count}, /diagnostics has several
    for name, s in stats.items():
        for topic, n in (s or {}).get('published', {}).items():
            publisher_of[topic] = (name, n)
            published_by.setdefault(topic, {})[name] = n
    receivers = {name: (s or {}).get('received', {}) for name, s in stats.items()}
    receivers[MONITOR] = monitor['received']
    messages = []
    for topic in COUNTED:
        source, published = publisher_of.get(topic, (None, 0))
        for name, received in receivers.items():
            if topic in received or (name == 'recorder' and stats.get('recorder')):
                got = received.get(topic, 0)
                # Counted commands answer an estimate; the controller's watchdog commands are
                # counted apart (its stats' watchdog_commands), so a subscriber may get more.
                messages.append({'topic': topic, 'publisher': source, 'published': published,
                                 'subscriber': name, 'received': got, 'lost': max(0, published - got)})
    in_bag = (stats.get('recorder') or {}).get('received') or {}
    for topic in sorted(set(in_bag) - set(COUNTED)):
        sources = published_by.get(topic, {})
        published, got = sum(sources.values()), in_bag[topic]
        messages.append({'topic': topic, 'publisher': '+'.join(sorted(sources)) or None, 'published': published,
                         'subscriber': 'recorder', 'received': got,
                         'lost': None if topic in NOT_COUNTED else max(0, published - got)})
    sim = stats.get('motor_sim') or {}
    truth = (sim.get('truth') or {}).get('alpha')
    estimator = stats.get('rukf_estimator') or {}
    final = estimator.get('final') or {}
    return {
        'sample_rate_achieved': sim.get('samples', 0) / sim['wall_time'] if sim.get('wall_time')
        else None,
        'estimator_latency': estimator.get('latency') or {},
        'samples_missed_by_estimator': estimator.get('samples_missed'),
        'duration_sim': sim.get('sim_time'),
        'wall_time': wall,
        'real_time_factor_achieved': (sim.get('sim_time') or 0.0) / sim['wall_time']
        if sim.get('wall_time') else None,
        'late_commands': sim.get('late_commands'),
        'late_fraction': (sim['late_commands'] / sim['commands_due']) if sim.get('commands_due') else None,
        'commands_due': sim.get('commands_due'),
        'lock_step': sim.get('lock_step'),
        'command_latency': sim.get('command_latency') or {},
        # Paced: how late motor_sim's samples went out against their wall-time deadlines (rukf_ros.nodes.pacer).
        'pacing': sim.get('pacing') or {},
        'watchdog_commands': (stats.get('controller') or {}).get('watchdog_commands'),
        # The rules for a graph that falls behind (docs/launch.md): how often each hop refused old data.
        'behind': {'samples_shed': estimator.get('samples_shed'),
                   'estimates_not_published': estimator.get('estimates_not_published'),
                   'stale_estimates': (stats.get('controller') or {}).get('stale_estimates'),
                   'stale_commands': sim.get('stale_commands'), 'future_commands': sim.get('future_commands'),
                   'command_timeouts': sim.get('command_timeouts'),
                   'timed_out_samples': sim.get('timed_out_samples')},
        'tracking_rms': monitor['tracking_rms'],
        'tracking_max': monitor['tracking_max'],
        'tracking_samples': monitor['tracking_samples'],
        'monitor_missing': monitor.get('missing_stamps'),
        'alpha_true': truth,
        'alpha_initial': final.get('alpha_first'),
        'alpha_final': final.get('alpha'),
        'alpha_final_std': final.get('alpha_std'),
        'messages': messages,
        'lost_total': sum(max(0, m['lost']) for m in messages if m['lost'] is not None),
        'dropped': {name: (s or {}).get('dropped', {}) for name, s in stats.items()},
        'exit_codes': exit_codes,
        'missing_stats': sorted(name for name, s in stats.items() if s is None),
        'output': str(output),
        'recording': str(bag_dir) if bag_dir is not None else None,
    }


def _fmt(values, digits=4):
    return '[' + ', '.join(f'{v:.{digits}g}' for v in values) + ']' if values else 'n/a'


def print_summary(s: dict, out=None) -> None:
    out = out or sys.stdout
    p = lambda *a: print(*a, file=out)  # noqa: E731
    rtf = s['real_time_factor_achieved']
    p(f'\nsimulated {s["duration_sim"] or 0:.3f} s in {s["wall_time"]:.1f} s wall'
      + (f' (real-time factor {rtf:.2f})' if rtf else ''))
    if s.get('lock_step'):
        p('latency: not applicable in lock-step (every sample waits for its command; stamps are simulated time)')
    else:
        for label, latency in (('estimator latency (encoder stamp -> estimate published, node clock)',
                                s.get('estimator_latency') or {}),
                               ('encoder -> command latency (motor_sim, wall clock)', s.get('command_latency') or {})):
            if latency:
                p(f'{label}: p50 {latency["p50"] * 1e3:.3f} ms, p99 {latency["p99"] * 1e3:.3f} ms, '
                  f'max {latency["max"] * 1e3:.3f} ms')
        pacing = s.get('pacing') or {}
        if pacing.get('lateness'):
            lateness = pacing['lateness']
            p(f'samples late on their deadline (> {pacing["late_tolerance"] * 1e3:.2f} ms): {pacing["late"]} of '
              f'{pacing["samples"]} ({pacing["late_fraction"] * 100:.2f} %), grid skipped ahead {pacing["skipped"]}; '
              f'lateness p50 {lateness["p50"] * 1e3:.3f} ms, p99 {lateness["p99"] * 1e3:.3f} ms, '
              f'max {lateness["max"] * 1e3:.3f} ms')
        if s.get('late_fraction') is not None:
            p(f'late torque commands: {s["late_commands"]} of {s["commands_due"]} ({s["late_fraction"] * 100:.2f} %)')
    p(f'tracking RMS (theta - theta_r): {s["tracking_rms"]:.5f} rad   max {s["tracking_max"]:.5f} rad')
    if s['alpha_final']:
        std = s['alpha_final_std'] or [math.nan] * 3
        pairs = ', '.join(f'{a:.4g} ± {d:.2g}' for a, d in zip(s['alpha_final'], std))
        p(f'alpha_hat final: [{pairs}]   truth {_fmt(s["alpha_true"])}   initial '
          f'{_fmt(s["alpha_initial"])}')
    p('messages (published -> received by each subscriber):')
    p(f'  {"topic":28s} {"publisher":15s} {"published":>9s}  {"subscriber":20s} {"received":>9s} {"lost":>5s}')
    for m in s['messages']:
        p(f'  {m["topic"]:28s} {str(m["publisher"]):15s} {m["published"]:9d}  '
          f'{m["subscriber"]:20s} {m["received"]:9d} ' + (f'{m["lost"]:5d}' if m['lost'] is not None else '    -'))
    if any(m['lost'] is None for m in s['messages']):
        p('  (-: status on wall-time timers, some from before the recorder found the topic: listed, not counted)')
    p(f'lost messages: {s["lost_total"]}   late torque commands: {s["late_commands"]}   '
      f'watchdog torque commands (not counted above): {s.get("watchdog_commands")}')
    behind = {k: v for k, v in (s.get('behind') or {}).items() if v}
    if behind:
        p('behind (old data refused): ' + ', '.join(f'{k} {v}' for k, v in behind.items()))
    dropped = {n: d for n, d in s['dropped'].items() if d}
    if dropped:
        p(f'dropped (bad input): {json.dumps(dropped)}')
    samples = round((s['duration_sim'] or 0) * 1000)
    cpu = {n: c for n, c in (s.get('cpu_seconds') or {}).items() if c is not None}
    if cpu and samples:
        p('CPU per 1 ms sample: ' + ', '.join(f'{n} {c / samples * 1e3:.3f} ms' for n, c in cpu.items()))
    p('exit codes: ' + ', '.join(f'{n} {c}' for n, c in s['exit_codes'].items()))
    if s['missing_stats']:
        p(f'no RUKF_STATS line from: {", ".join(s["missing_stats"])}')
    if s.get('stopped_because'):
        p(f'stopped early: {s["stopped_because"]}')
    if s.get('log_errors'):
        p('logs not written in full: ' + ', '.join(s['log_errors'].values()))
    p(f'recording: {s["recording"] or "none (recorder not started)"}')
    p(f'run folder: {s["output"]} (summary.json, logs/)')


def succeeded(summary: dict) -> bool:
    return (all(code == 0 for code in summary['exit_codes'].values()) and summary['lost_total'] == 0
            and not summary['missing_stats'] and not summary['interrupted'] and not summary.get('stopped_because'))
