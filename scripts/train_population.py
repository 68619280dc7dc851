"""Train a population of distinct policies (PPO, IPD, WSR or TNB); see --help.

Example: python scripts/train_population.py --env Hopper-v5 --method ipd --members 3 --timesteps 100000
"""

import sys

from agents.apps.train import main

if __name__ == "__main__":
    sys.exit(main())
