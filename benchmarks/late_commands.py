"""Late torque commands: the estimator told the torque the drive applied (effort) against the command paired
by stamp (today's ``torque_source: command``), side by side on the same plant, disturbance and delays
(rukf_ros.experiment.late_commands). Tracking RMS and the final friction estimate; ratio command / effort."""
from rukf_ros.experiment.late_commands import run_late_commands

CASES = ((0.0, 0), (0.5, 3), (0.7, 10))


def run(quick: bool = False) -> None:
    duration = 10.0 if quick else 60.0
    print(f'{duration:g} s offline closed loop, UKF; each command late by 1..max samples with the given probability')
    print('| late prob. | max delay | torque from | tracking RMS (mrad) | ratio | alpha_hat final | max alpha error |')
    print('|---:|---:|---|---:|---:|---|---:|')
    for probability, delay in CASES:
        results = {source: run_late_commands(source, duration=duration, late_probability=probability,
                                             max_delay=max(delay, 1))
                   for source in ('effort', 'command')}
        for source, r in results.items():
            ratio = r.tracking_rms / results['effort'].tracking_rms
            alpha = ', '.join(f'{a:.3f}' for a in r.alpha_final)
            print(f'| {probability:.1f} | {delay} | {source} | {r.tracking_rms * 1e3:.3f} | {ratio:.2f} | '
                  f'[{alpha}] | {r.alpha_error * 100:.1f} % |')
