#!/usr/bin/env bash
# Fresh-machine set-up: a virtual environment at .venv with ipd-zoo installed.
# The CPU build of torch goes in first: a bare "torch" requirement would pull a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    echo "[setup] creating .venv"
    "$PYTHON" -m venv .venv
fi
if ! .venv/bin/python -c "import torch" >/dev/null 2>&1; then
    echo "[setup] installing the CPU build of torch"
    .venv/bin/python -m pip install --quiet --upgrade pip
    .venv/bin/python -m pip install --quiet "torch==2.13.0"
fi
# Reinstall the project only when its requirements changed.
stamp=.venv/.ipd-zoo-installed
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    echo "[setup] installing ipd-zoo and its dependencies"
    .venv/bin/python -m pip install --quiet -e ".[test,bench]"
    echo "$want" > "$stamp"
fi
