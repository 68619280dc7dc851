"""Train a population of distinct policies (PPO, IPD, WSR or TNB); see --help.

Example: python scripts/train_population.py --env Hopper-v5 --method ipd --members 3 --timesteps 100000
"""

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
