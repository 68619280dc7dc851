#!/usr/bin/env bash
# The main job: set up (if needed), train a small 3-member IPD population on Hopper-v5, print
# its members (return, uniqueness to the earlier members, share of training episodes the
# constraint ended), then film them: one video per member and a motion strip of their gaits.
# Resumable: run it again after an interruption. Extra arguments go to train_population.py.
#
# Why these numbers (README, "The main job"): three members of 500k steps fit the job's 10
# minutes on a 2-core machine (measured: 525 s on a fresh clone, set-up included, RESULTS 5h);
# at r0 = 0.5 the constraint ends some of the last member's
# early training episodes and lets it learn past them (at 0.8 it ended most episodes and
# held the members back). A member whose deterministic return is under 2000 (a PPO seed that
# stands or falls early, RESULTS 6b) is trained again from a fresh seed, at most 3 times in all.
# The members train with PPO's defaults: 128-128 networks (actor and critic), each member kept at
# the iteration whose mean action did best in deterministic episodes (--select eval), the setting
# that put every one of ten Hopper seeds at 2500 or more at 1M (RESULTS 6n, 6v).
# Set-up installs only the extras the job needs (training, the report, the videos).
# THRESHOLD=..., RETRY_BELOW=... (none: no retries; a run directory made before retries
# resumes only with RETRY_BELOW=none) and OUT=... change them.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/hopper-ipd}
THRESHOLD=${THRESHOLD:-0.5}
RETRY_BELOW=${RETRY_BELOW:-2000}

retry=(--retry-below "$RETRY_BELOW" --attempts 3)
case "$RETRY_BELOW" in none | "") retry=() ;; esac

IPD_ZOO_EXTRAS=${IPD_ZOO_EXTRAS:-train,report,render} bash scripts/setup.sh
.venv/bin/python scripts/train_population.py \
    --env Hopper-v5 --method ipd --members 3 --timesteps 500000 --threshold "$THRESHOLD" \
    "${retry[@]}" --out "$OUT" "$@"

echo
echo "filming the members (one deterministic episode each, off-screen)..."
if .venv/bin/python scripts/watch.py "$OUT/population" --every 4 --out "$OUT/watch" \
        > "$OUT/watch.log" 2>&1; then
    sed 's/^/  /' "$OUT/watch.log"
    echo "gaits: $OUT/watch/motion_strip.png (a video per member beside it)"
else
    echo "could not film the members: $(tail -n 1 "$OUT/watch.log")" >&2
fi
