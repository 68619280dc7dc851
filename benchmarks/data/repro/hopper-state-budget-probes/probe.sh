#!/bin/bash
# usage: probe.sh R0 BOUND  -- state-IPD, 3 members x 500k, against run 6's PPO members, old (64-64, best) settings
export PYTHONPATH=/work/frozen/sb
cd /work/frozen/sb
R0=$1; B=$2
exec .venv/bin/python -m agents.apps.train --env Hopper-v5 --method ipd --metric state --members 3 --timesteps 500000 \
  --threshold $R0 --bound $B --start-step 20 --seed 500 \
  --peers-from /work/runs/state-budget/ppo-peers \
  --hidden 64,64 --select best --ppo '{"critic_hidden": [64, 64]}' --cores 1 --no-progress \
  --out /work/runs/state-budget/r0=$R0,b=$B/Hopper-v5/ipd
