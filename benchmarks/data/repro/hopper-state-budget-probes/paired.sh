#!/bin/bash
# A: plain PPO on run 12's member seeds (--seed 500) and old defaults; B: state-IPD r0 0.8, b 100 on the new defaults
export PYTHONPATH=/work/frozen/sb
cd /work/frozen/sb
case $1 in
A) exec .venv/bin/python -m agents.apps.train --env Hopper-v5 --method ppo --members 5 --timesteps 1000000 --seed 500 \
     --hidden 64,64 --select best --ppo '{"critic_hidden": [64, 64]}' --cores 1 --no-progress \
     --out /work/runs/state-5x1m/ppo-seed500-old/Hopper-v5/ppo ;;
B) exec .venv/bin/python -m agents.apps.train --env Hopper-v5 --method ipd --metric state --members 5 --timesteps 1000000 \
     --threshold 0.8 --bound 100 --start-step 20 --seed 500 --peers-from /work/runs/state-budget/ppo-peers --cores 1 --no-progress \
     --out /work/runs/state-5x1m/r0=0.8,b=100,new-defaults/Hopper-v5/ipd ;;
esac
