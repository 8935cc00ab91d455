#!/usr/bin/env bash
# The main job: the full simulated closed loop (motor_sim, rukf_estimator, controller, recorder as
# separate ROS 2 processes on simulated time), recorded to a rosbag2 MCAP bag, then a summary.
# Sets up (or reuses) the pinned virtual environment first. Options go to `rukf-closed-loop`
# (`scripts/main.sh --help`). It stays the graph of separate processes; to run fast, one flag:
# `scripts/main.sh --compose fused` (the whole loop in one process and one loop, docs/launch.md).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
. scripts/bootstrap.sh
exec rukf-closed-loop "$@"
