"""Plot population runs: return against uniqueness (the paper's Fig. 3) and learning curves.

    .venv/bin/python scripts/plot_population.py runs/hopper-ppo runs/hopper-ipd

The same program is installed as ``ipd-plot``; ``--help`` lists the flags. The work is done by
:mod:`agents.apps.plot`.
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents.apps.plot import main  # noqa: E402

if __name__ == "__main__":
    main()
