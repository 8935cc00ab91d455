"""The fused loop on the wall clock through a stall of its own process: the estimator's callback sleeps 30 ms once
(longer than the controller's max_estimate_age, 3 ms, and the drive's command timeout). The loop is one sequence,
so every member is late alike and catches up; the members downstream of the drive keep the time of its newest
sample (fused_loop.py), so the estimates of the catch-up are not refused as stale and the drive is never left
without a command for its sample. Judged on the wall clock instead, every one of them was refused and the motor
braked (a 13 ms stall in a recorded live run gave 0.79 rad of tracking error). Wall-clock runs, but what is asserted
holds however slow the machine: the ages are measured on the loop's own sample clock."""
import json
import subprocess
import sys
from pathlib import Path

RUNNER = 'import sys; from rukf_ros.runner.closed_loop import main; sys.exit(main())'

#: A --prefix program for fused_loop: the estimator's encoder callback stalls once, then the fused loop runs as
#: the runner started it (its argv is "<python> -c <code> <args>").
STALL = '''
import sys
import time

from rukf_ros.nodes.rukf_estimator import EstimatorNode

original = EstimatorNode._on_encoder
calls = [0]


def stalled(self, data):
    calls[0] += 1
    if calls[0] == 500:
        time.sleep(0.03)
    return original(self, data)


EstimatorNode._on_encoder = stalled
at = sys.argv.index('-c')
code = sys.argv[at + 1]
sys.argv = ['-c'] + sys.argv[at + 2:]
exec(compile(code, '<fused_loop>', 'exec'))
'''


def test_a_stall_of_the_fused_loop_is_not_answered_with_zero_torque_or_a_brake(tmp_path):
    wrapper = tmp_path / 'stall.py'
    wrapper.write_text(STALL)
    output = tmp_path / 'run'
    done = subprocess.run([sys.executable, '-c', RUNNER, '--output', str(output), '--quiet', '--no-record',
                           '--compose', 'fused', '--clock', 'wall', '--real-time-factor', '1', '--duration', '2',
                           '--prefix', f'fused_loop={sys.executable} {wrapper}'],
                          capture_output=True, text=True, timeout=600)
    summary_path = output / 'summary.json'
    assert summary_path.is_file(), done.stdout + done.stderr
    summary = json.loads(summary_path.read_text())
    behind = summary['behind']
    print(json.dumps(behind), summary.get('late_commands'))
    assert summary['exit_codes'] == {'fused_loop': 0}, done.stdout + done.stderr
    assert behind['stale_estimates'] == 0
    assert behind['timed_out_samples'] == 0 and behind['command_timeouts'] == 0


def _recorded(output: Path, *extra):
    from rukf_ros.bag.reader import BagReader

    done = subprocess.run([sys.executable, '-c', RUNNER, '--output', str(output), '--quiet', '--compose', 'fused',
                           '--duration', '3', *extra], capture_output=True, text=True, timeout=600)
    assert (output / 'summary.json').is_file(), done.stdout + done.stderr
    series = BagReader(output / 'bag').joint_states(['/rukf/state_estimate', '/rukf/friction_parameters',
                                                     '/motor/torque_command'])
    return json.loads((output / 'summary.json').read_text()), series


def test_live_on_the_wall_clock_the_fused_loop_controls_exactly_as_in_lock_step(tmp_path):
    # The drive waits for each sample's command and the members judge ages on the loop's sample clock, so however
    # late the loop runs (a loaded machine), it computes what lock-step computes: every estimate, friction estimate
    # and command the same, bit for bit (the stamps differ: simulated time against wall time).
    lock_step, expected = _recorded(tmp_path / 'lock_step')
    live, got = _recorded(tmp_path / 'live', '--clock', 'wall', '--real-time-factor', '1')
    print(json.dumps(live['pacing']), live['late_commands'])
    assert lock_step['lost_total'] == live['lost_total'] == 0
    for topic, series in expected.items():
        other = got[topic]
        assert len(series.stamp) == len(other.stamp) == 3000, topic
        for field in ('position', 'velocity', 'effort'):
            assert (getattr(series, field).tobytes() == getattr(other, field).tobytes()), (topic, field)
