#!/usr/bin/env bash
# Runs the test suite. Sets up (or reuses) the pinned virtual environment first.
# Extra arguments go to pytest, e.g. `scripts/test.sh -k rukf -x`.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
. scripts/bootstrap.sh
exec python -m pytest -ra "$@"
