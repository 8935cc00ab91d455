"""Node cost: where each node's CPU goes per 1 ms sample in the lock-step main job (``rukf-closed-loop``:
motor_sim, rukf_estimator, controller, recorder as processes on simulated time, recorded), before and after
the per-message cuts, side by side in one run.

Two measurements per variant:

1. **Process CPU per sample, unprofiled**: user + system time of each process (its DDS threads included)
   of a long and a short run, differenced, over the samples in between, so start-up (imports, discovery,
   ~1-2 s of CPU) drops out.
2. **Where it goes**: the same run with every node process's spinning thread under cProfile in that
   thread's CPU time (``RUKF_PROFILE``, ``RUKF_PROFILE_TIMER=cpu``), the functions summed into
   categories (per sample, us):

   * *take + dispatch*: the executor (rclpy's C++ EventsExecutor or the Python SingleThreadedExecutor):
     taking each message from DDS, deserialising a typed one, calling the callback; what is left of the
     thread's time once the other categories are taken out;
   * */clock*: rclpy's time source (the ``/clock`` callback, the Clock message it builds) plus its share
     of the executor's C++ time (its events over all events), or the recorder's ``/clock`` decoding;
   * *maths*: the core (plant, filter, control law and reference);
   * *messages*: building and reading the CDR bytes (rukf_ros.cdr, the input checks);
   * *node logic*: the rest of the nodes' callbacks -- input rules, the controller's pairing of the two
     estimate topics, the watchdog, counters;
   * *publish*: rclpy's publish (the DDS write to every matched reader);
   * *diagnostics*: building and publishing ``/diagnostics`` (1 Hz wall);
   * *bag writing* (recorder): the MCAP writer.

   cProfile costs about a microsecond per Python call, so Python-heavy categories read high; the C++
   parts (publish, the executor's take) are near their true cost. The sum is the profiled thread's CPU.

Variants: ``before`` (the per-message path as it was: the estimator subscribes the torque commands
(``torque_source auto``), /clock with every sample) and ``after`` (the runner's defaults now), each recorded
(the main job), plus unrecorded lock-step (``after``: /clock every 10th sample, which a recorder would not
allow; ``after, clock/10``: recorded all the same, what coarse receive times would save). The composed
containers (``--compose``: estimator + controller in one process, one executor; ``--compose all``, "whole loop":
motor_sim with them; ``--compose fused``, the fast layout: one loop handing each message on by a direct call, the
recorder a node of that process on its own thread, profiled apart) are profiled as one thread each.

    python -m benchmarks.run node_cost [--quick]
"""
import math
import os
import pstats
import tempfile
from pathlib import Path

os.environ.setdefault('ROS_DOMAIN_ID', str(101 + os.getpid() % 100))
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from rukf_ros.runner import closed_loop  # noqa: E402  (after the domain is chosen)

#: What the old per-message path was: runner settings, and the environment of the node processes.
BEFORE = ['--set', 'rukf_estimator.torque_source=auto', '--set', 'motor_sim.clock_decimation=1']
BEFORE_ENV = {'RUKF_BAG_WRITE': 'mcap'}
#: (label, runner arguments, environment), in print order.
VARIANTS: tuple[tuple[str, list[str], dict[str, str]], ...] = (
    ('before', BEFORE, BEFORE_ENV),
    ('after', [], {}),
    ('before, no rec', ['--no-record', *BEFORE], BEFORE_ENV),
    ('after, no rec', ['--no-record'], {}),
    ('after, compose', ['--compose'], {}),
    ('after, whole loop', ['--compose', 'all'], {}),
    ('after, fused', ['--compose', 'fused'], {}),
    ('after, clock/10', ['--set', 'motor_sim.clock_decimation=10'], {}),
)
CATEGORIES = ('take + dispatch', '/clock', 'maths', 'messages', 'node logic', 'publish', 'diagnostics',
              'bag writing')

# (file suffix, function name) of what each category counts, cumulative (the roots do not call each other).
_MATHS = (('dynamics/motor.py', 'advance'), ('dynamics/motor.py', 'friction_torque'),
          ('dynamics/encoder.py', 'measure'), ('friction_estimator.py', 'step_values'),
          ('control/law.py', 'torque'), ('control/reference.py', 'evaluate'))
_MESSAGES = (('cdr/joint_state.py', 'encode'), ('cdr/joint_state.py', 'decode_tuple'),
             ('nodes/joint_state.py', 'check_joint'), ('cdr/clock.py', 'encode'))
_PUBLISH = (('rclpy/publisher.py', 'publish'),)
_DIAGNOSTICS = (('nodes/diagnostics.py', 'publish'),)
_TIME_SOURCE = (('rclpy/time_source.py', 'clock_callback'), ('rosgraph_msgs/msg/_clock.py', '__init__'),
                ('cdr/clock.py', 'decode'))    # the recorder's own reading of /clock
_BAG = (('bag/writer.py', 'write'),)
#: Files whose functions' own time is node logic, with what they call outside the project.
_LOGIC_FILES = ('rukf_ros/nodes/motor_sim.py', 'rukf_ros/nodes/rukf_estimator.py', 'rukf_ros/nodes/controller.py',
                'rukf_ros/nodes/recorder.py', 'rukf_ros/nodes/runtime.py', 'rukf_ros/nodes/base.py',
                'rukf_ros/nodes/fused_loop.py',
                'rukf_ros/nodes/stats.py', 'rukf_ros/nodes/joint_state.py', 'rukf_ros/control/supervisor.py',
                'rukf_ros/motor_estimator/input_rules.py', 'rukf_ros/motor_estimator/stamp_rules.py')
#: What node code calls that belongs to the executor (take + dispatch), not to the node.
_EXECUTOR_NAMES = ('spin_once', 'take_message', 'ok', 'sleep')


def _matching(stats: dict, wanted) -> list:
    return [key for key in stats if any(key[0].endswith(f) and key[2] == name for f, name in wanted)]


def _cumulative(stats: dict, wanted, within=None) -> float:
    """Cumulative seconds of the functions ``wanted``; with ``within``: only of their calls made directly
    by those functions."""
    total = 0.0
    for key in _matching(stats, wanted):
        _, _, _, cumulative, callers = stats[key]
        if within is None:
            total += cumulative
        else:
            total += sum(c[3] for caller, c in callers.items()
                         if any(caller[0].endswith(f) and caller[2] == n for f, n in within))
    return total


def _calls(stats: dict, wanted) -> int:
    return sum(stats[key][1] for key in _matching(stats, wanted))


def _node_logic(stats: dict, excluded: set) -> float:
    """Own time of the node-logic functions, plus what they call outside the project (rclpy clock and
    timers, builtins) except publishing and the executor."""
    def logic(key):
        return any(key[0].endswith(f) for f in _LOGIC_FILES) and key not in excluded
    total = 0.0
    for key, (_, _, own, _, callers) in stats.items():
        if logic(key):
            total += own
        elif ('rukf_ros/' not in key[0] and key not in excluded
              and not any(name in key[2] for name in _EXECUTOR_NAMES)):
            total += sum(c[3] for caller, c in callers.items() if logic(caller))
    return total


def breakdown(path: Path, samples: int) -> dict[str, float]:
    """The categories (us per sample) of one profile (see the module docstring)."""
    stats = pstats.Stats(str(path)).stats
    total = sum(entry[2] for entry in stats.values())
    out = dict.fromkeys(CATEGORIES, 0.0)
    out['maths'] = _cumulative(stats, _MATHS)
    out['messages'] = _cumulative(stats, _MESSAGES)
    out['diagnostics'] = _cumulative(stats, _DIAGNOSTICS)
    out['publish'] = _cumulative(stats, _PUBLISH) - _cumulative(stats, _PUBLISH, within=_DIAGNOSTICS)
    out['bag writing'] = _cumulative(stats, _BAG)
    time_source = _cumulative(stats, _TIME_SOURCE)
    excluded = set(_matching(stats, _MATHS + _MESSAGES + _PUBLISH + _DIAGNOSTICS + _TIME_SOURCE + _BAG))
    out['node logic'] = _node_logic(stats, excluded)
    # The EventsExecutor's C++ spin_once takes and dispatches every event; /clock's share of it by count.
    clock_events = _calls(stats, (('rclpy/time_source.py', 'clock_callback'),))
    executor_self = sum(entry[2] for key, entry in stats.items() if key[2].endswith('_rclpy_pybind11.spin_once>'))
    callbacks = [key for key in stats if any(key[0].endswith(f) for f in _LOGIC_FILES) and key[2].startswith('_on_')]
    events = clock_events + sum(stats[key][1] for key in callbacks)
    clock_share = executor_self * clock_events / events if events else 0.0
    out['/clock'] = time_source + clock_share
    out['take + dispatch'] = total - sum(out[c] for c in CATEGORIES if c != 'take + dispatch')
    return {c: v / samples * 1e6 for c, v in out.items()}


def _loop(output: Path, duration: float, extra: list[str], env: dict[str, str], profile_dir: Path = None) -> dict:
    """One run of the closed loop; ``env`` (and the profiling variables) go to the node processes."""
    env = dict(env)
    if profile_dir is not None:
        env.update(RUKF_PROFILE=str(profile_dir), RUKF_PROFILE_TIMER='cpu')
    saved = {name: os.environ.get(name) for name in env}
    os.environ.update(env)
    try:
        args = closed_loop.build_parser().parse_args(
            ['--quiet', '--output', str(output), '--duration', str(duration), *extra])
        return closed_loop.run(args)
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _check(summary: dict, label: str) -> None:
    if summary.get('lost_total') or any(summary.get('exit_codes', {}).values()):
        print(f'  ({label}: lost {summary.get("lost_total")}, exit codes {summary.get("exit_codes")})')


def measure(tmp: Path, label: str, extra: list[str], env: dict[str, str], short: float, long: float) -> dict:
    """Process CPU per sample (differenced), the real-time factor of the long run, the profiled categories."""
    name = label.replace(' ', '_').replace(',', '')
    runs = {d: _loop(tmp / f'{name}_{d:g}', d, extra, env) for d in (short, long)}
    for s in runs.values():
        _check(s, label)
    samples = round((long - short) * 1000)
    cpu = {}
    for process, seconds in (runs[long]['cpu_seconds'] or {}).items():
        before = (runs[short]['cpu_seconds'] or {}).get(process)
        if seconds is not None and before is not None:
            cpu[process] = (seconds - before) / samples * 1e3
    profile_dir = tmp / f'{name}_profiles'
    profile_dir.mkdir()
    _check(_loop(tmp / f'{name}_profiled', long, extra, env, profile_dir), label)
    samples_long = round(long * 1000)
    profiles = {p.stem: breakdown(p, samples_long) for p in sorted(profile_dir.glob('*.prof'))}
    return {'cpu': cpu, 'profiles': profiles, 'rtf': runs[long]['real_time_factor_achieved'],
            'rms': runs[long]['tracking_rms']}


def _print_cpu(results: dict[str, dict]) -> None:
    labels = list(results)
    processes = []
    for r in results.values():
        processes += [p for p in r['cpu'] if p not in processes]
    print('### process CPU per 1 ms sample, unprofiled (ms; long - short run), and the real-time factor')
    print(f'{"process":22s}' + ''.join(f'{lab:>17s}' for lab in labels))
    for process in processes:
        cells = [results[lab]['cpu'].get(process) for lab in labels]
        print(f'{process:22s}' + ''.join(f'{c:17.3f}' if c is not None else f'{"-":>17s}' for c in cells))
    totals = [sum(results[lab]['cpu'].values()) for lab in labels]
    print(f'{"all processes":22s}' + ''.join(f'{t:17.3f}' for t in totals))
    print(f'{"real-time factor":22s}' + ''.join(f'{results[lab]["rtf"] or math.nan:17.2f}' for lab in labels))
    print(f'{"tracking RMS (mrad)":22s}' + ''.join(f'{(results[lab]["rms"] or math.nan) * 1e3:17.4f}'
                                                   for lab in labels))


def _print_profiles(results: dict[str, dict]) -> None:
    nodes = []
    for r in results.values():
        nodes += [n for n in r['profiles'] if n not in nodes]
    for node in nodes:
        present = [lab for lab in results if node in results[lab]['profiles']]
        print(f'\n### {node}: spinning thread CPU per sample, profiled (us)')
        print(f'{"":18s}' + ''.join(f'{lab:>17s}' for lab in present))
        for category in CATEGORIES:
            cells = [results[lab]['profiles'][node][category] for lab in present]
            if all(abs(c) < 0.05 for c in cells):
                continue
            print(f'{category:18s}' + ''.join(f'{c:17.1f}' for c in cells))
        sums = [sum(results[lab]['profiles'][node].values()) for lab in present]
        print(f'{"thread total":18s}' + ''.join(f'{c:17.1f}' for c in sums))


def run(quick: bool) -> None:
    short, long = (1.0, 3.0) if quick else (2.0, 10.0)
    variants = VARIANTS[:2] if quick else VARIANTS
    print(f'lock-step, default estimator, {long:g} s and {short:g} s simulated per variant; load average '
          f'{os.getloadavg()[0]:.1f} at the start')
    with tempfile.TemporaryDirectory(prefix='rukf_bench_nodes_') as tmp:
        results = {label: measure(Path(tmp), label, extra, env, short, long) for label, extra, env in variants}
    _print_cpu(results)
    _print_profiles(results)
    print(f'\nload average at the end {os.getloadavg()[0]:.1f}')
