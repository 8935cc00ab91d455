"""Synthetic bags shaped like a closed-loop recording, for tests and benchmarks.

The values are closed-form (angle ``0.5 sin(2 pi t)``, torque ``0.4 cos(2 pi t)``, the fake estimate equal
to the angle), so a reader of the bag can be checked value by value.
"""
import math

from rukf_ros.cdr import encode_clock
from rukf_ros.cdr import joint_state as jsc

from . import metadata as md
from .types import CLOCK, JOINT_STATE
from .writer import BagWriter

DATA_QOS = md.qos_profile(depth=100)
CLOCK_QOS = md.qos_profile(depth=10)


def write_run(path, samples=500, dt_ns=1_000_000, *, with_estimates=True, compression='zstd', **writer_args):
    """Write a bag with /clock, the encoder, the torque command and (optionally) estimates, one sample
    every ``dt_ns``. Returns ``{topic: messages written}``."""
    with BagWriter(path, compression=compression, **writer_args) as writer:
        clock = writer.add_topic('/clock', CLOCK, [CLOCK_QOS])
        encoder = writer.add_topic('/motor/encoder', JOINT_STATE, [DATA_QOS])
        torque = writer.add_topic('/motor/torque_command', JOINT_STATE, [DATA_QOS])
        if with_estimates:
            estimate = writer.add_topic('/rukf/state_estimate', JOINT_STATE, [DATA_QOS])
            params = writer.add_topic('/rukf/friction_parameters', JOINT_STATE, [DATA_QOS])
        for k in range(samples):
            t_ns = k * dt_ns
            t = t_ns * 1e-9
            angle = 0.5 * math.sin(2 * math.pi * t)
            writer.write(clock, t_ns, encode_clock(t_ns))
            writer.write(encoder, t_ns, jsc.encode(t_ns, ['motor_joint'], [angle]))
            if with_estimates:
                writer.write(estimate, t_ns + 1, jsc.encode(
                    t_ns, ['motor_joint', 'motor_joint_std'], [angle, 1e-3], [0.0, 1e-2], [0.1, 1e-2]))
                writer.write(params, t_ns + 1, jsc.encode(
                    t_ns, ['alpha0', 'alpha1', 'alpha2', 'alpha0_std', 'alpha1_std', 'alpha2_std'],
                    [0.3, 0.2, 0.02, 0.01, 0.01, 0.001]))
            writer.write(torque, t_ns + 2, jsc.encode(t_ns, ['motor_joint'], effort=[0.4 * math.cos(2 * math.pi * t)]))
        return writer.message_counts()
