#!/usr/bin/env bash
# Runs the test suite beside CPU hogs, to show that no test depends on wall-clock speed.
# `scripts/test_under_load.sh [pytest args]`: the arguments go to scripts/test.sh (e.g. --fast, -k, a file).
# RUKF_LOAD_HOGS (default 2) busy loops run meanwhile; they end with this script (exit, error or Ctrl-C).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

hogs=()
stop_hogs() {
  if [ "${#hogs[@]}" -gt 0 ]; then
    kill "${hogs[@]}" 2>/dev/null || true
    wait "${hogs[@]}" 2>/dev/null || true
    hogs=()
  fi
}
trap stop_hogs EXIT
trap 'stop_hogs; exit 130' INT
trap 'stop_hogs; exit 143' TERM

. scripts/bootstrap.sh         # set up first: the hogs are for the tests, not for pip
for _ in $(seq 1 "${RUKF_LOAD_HOGS:-2}"); do
  ( trap - INT TERM; while :; do :; done ) &
  hogs+=("$!")
done
echo "rukf_ros: ${#hogs[@]} CPU hogs running (pids ${hogs[*]}); load before the tests: $(cut -d' ' -f1-3 /proc/loadavg)" >&2

status=0
start=$SECONDS
scripts/test.sh "$@" || status=$?
echo "rukf_ros: tests beside ${#hogs[@]} CPU hogs: exit status $status after $((SECONDS - start)) s;" \
     "load average $(cut -d' ' -f1-3 /proc/loadavg)" >&2
exit "$status"
