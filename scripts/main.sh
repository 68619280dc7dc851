#!/usr/bin/env bash
# The main job: set up (if needed), train a small 3-member IPD population on Hopper-v5 and
# print its members (return, uniqueness to the nearest earlier member, early ratio).
# Resumable: run it again after an interruption. Extra arguments go to train_population.py.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python scripts/train_population.py \
    --env Hopper-v5 --method ipd --members 3 --timesteps 300000 --out runs/hopper-ipd "$@"
