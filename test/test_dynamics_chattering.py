"""The rukf-chattering command: numbers printed, figure written, Euler chatters and Filippov does not."""
import re

import numpy as np

from rukf_ros.dynamics import MotorParameters, motor_eps_max
from rukf_ros.experiment.chattering import chattering_study, main, planar_sliding_example


def test_study_amplitudes_and_eps_max():
    study = chattering_study(dt=1e-3, t_end=2.5)
    assert study.eps_max == motor_eps_max(MotorParameters(), 1e-3, 0.8)
    assert 0.1 * study.eps_max < study.amplitude_euler <= study.eps_max
    assert study.amplitude_filippov * 100.0 <= study.amplitude_euler
    # Both runs see the same stuck samples, and Euler's omega changes sign there over and over.
    flips = np.count_nonzero(np.diff(np.sign(study.omega_euler[study.stuck])) != 0)
    assert flips > 50


def test_planar_example_slides_along_x1_zero():
    times, euler, filippov = planar_sliding_example()
    after = times > 0.5                                          # reached the surface by then
    assert np.abs(filippov[after, 0]).max() < 1e-12
    assert np.abs(euler[after, 0]).max() > 1e-3                  # Euler bounces across it
    # Along the surface both move up at the averaged speed; Filippov's x2 is the exact sliding speed.
    assert filippov[-1, 1] > filippov[after][0, 1]


def test_command_prints_figures_and_writes_png(tmp_path, capsys):
    out = tmp_path / 'fig' / 'chattering.png'
    assert main(['--output', str(out), '--t-end', '2.5']) == 0
    text = capsys.readouterr().out
    eps = float(re.search(r'eps_max \(eq\. 6\)\s+= (\S+)', text).group(1))
    euler = float(re.search(r'amplitude, Euler\s+= (\S+)', text).group(1))
    filippov = float(re.search(r'amplitude, Filippov\s+= (\S+)', text).group(1))
    assert eps > euler > 100 * filippov
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
