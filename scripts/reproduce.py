"""The paper's experiment: populations of every method on every task, as a resumable grid on Ray; see --help.

Example: python scripts/reproduce.py --tasks Hopper-v5 --methods ppo,ipd --members 10 --timesteps paper --out runs/repro
"""

import sys

from agents.apps.reproduce import main

if __name__ == "__main__":
    sys.exit(main())
