"""A robot's /joint_states, from a process of its own (test_robot_e2e.py starts it): 7 joints, BEST_EFFORT (the
sensor-data convention), stamps at 250 Hz with +-10 % jitter, the tracked joint ``wrist_motor`` driven by the
simulated motor (encoder angle; effort = the torque applied over the interval before, or NaN with
``--no-effort``, as ros2_control reports a missing interface); the other joints hold noise.

Lock-step, not paced by the wall clock: sample k+1 is published once the estimate of sample k has come back,
or after ANSWER_WAIT (the estimator may rightly not answer a sample: a gated outlier), so at most one sample is
in flight: a loaded machine slows the run, and nothing overflows a queue. Prints one line
``ROBOT_STREAM {json}`` at the end.

    python robot_joint_states.py <seconds> [--no-effort]   (ROS args after --ros-args)
"""
import json
import math
import sys
import time

import numpy as np
import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from rukf_ros.dynamics.encoder import Encoder
from rukf_ros.dynamics.motor import MotorParameters, MotorPlant
from rukf_ros.nodes.joint_state import joint_state, stamp_ns
from rukf_ros.nodes.qos import DATA_QOS

JOINTS = ['shoulder_pan', 'shoulder_lift', 'elbow', 'wrist_motor', 'wrist_1', 'wrist_2', 'gripper']
OURS = JOINTS.index('wrist_motor')
RATE = 250.0
JITTER = 0.1
ANSWER_WAIT = 1.0      # wall s: for liveness only; a late answer changes nothing but the pace
SENSOR_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                        history=HistoryPolicy.KEEP_LAST, depth=5)


def main(argv):
    seconds = float(argv[1])
    with_effort = '--no-effort' not in argv
    rclpy.init(args=argv)
    node = rclpy.create_node('robot_driver')
    publisher = node.create_publisher(JointState, '/joint_states', SENSOR_QOS)
    answered = set()
    node.create_subscription(JointState, '/rukf/state_estimate',
                             lambda msg: answered.add(stamp_ns(msg.header.stamp)), DATA_QOS)
    deadline = time.monotonic() + 60.0
    while publisher.get_subscription_count() < 1 or node.count_publishers('/rukf/state_estimate') < 1:
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() > deadline:
            print('ROBOT_STREAM {"error": "no estimator"}', flush=True)
            return 1
    rclpy.spin_once(node, timeout_sec=0.5)        # let the estimate subscription match too
    rng = np.random.default_rng(22)
    plant, encoder = MotorPlant(MotorParameters(), substep=1e-4), Encoder(4096)
    period = 1.0 / RATE
    t, applied, k, unanswered = 0.0, 0.0, 0, 0
    while t < seconds:
        stamp = 1_000_000_000 + int(round(t * 1e9))
        position, velocity, effort = rng.normal(0, 1, 7), rng.normal(0, 1, 7), rng.normal(0, 5, 7)
        position[OURS] = float(encoder.measure(plant.theta))
        effort[OURS] = applied if with_effort else math.nan
        publisher.publish(joint_state(stamp, JOINTS, position, velocity, effort))
        end = time.monotonic() + ANSWER_WAIT
        while stamp not in answered and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.01)
        unanswered += stamp not in answered
        following = (k + 1 + rng.uniform(-JITTER, JITTER)) * period
        applied = 0.9 * math.sin(2 * math.pi * t / 2.0) + 0.3 * math.sin(2 * math.pi * 3.1 * t)
        plant.advance(applied, following - t)
        t, k = following, k + 1
    print('ROBOT_STREAM ' + json.dumps({'published': k, 'unanswered': unanswered}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
