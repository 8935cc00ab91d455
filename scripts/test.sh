#!/usr/bin/env bash
# Runs the test suite. Sets up (or reuses) the pinned virtual environment first.
# Extra arguments go to pytest, e.g. `scripts/test.sh -k rukf -x`.
# `--fast` (first argument) runs the fast tier only, the tests not marked slow (test/tiers.py): about a minute.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
. scripts/bootstrap.sh
if [[ "${1:-}" == --fast ]]; then
  shift
  exec python -m pytest -ra -m 'not slow' "$@"
fi
exec python -m pytest -ra "$@"
