#!/usr/bin/env bash
# Set up (if needed) and run the whole test suite, one pytest worker per core (pytest-xdist;
# a test file's tests stay on one worker, so its module fixtures are built once). Extra
# arguments go to pytest, e.g. `bash scripts/test.sh -m "not slow"` for the fast part only,
# or `-n 0` for one process.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python -m pytest -n auto --dist loadfile "$@"
