"""Evaluate a population store: return and uniqueness of every member, optionally against a reference.

    .venv/bin/python scripts/evaluate_population.py runs/hopper-ipd/population \
        --reference runs/hopper-ppo/population --episodes 10

The same program is installed as ``ipd-evaluate``; ``--help`` lists the flags. The work is done
by :mod:`agents.apps.evaluate`.
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents.apps.evaluate import main  # noqa: E402

if __name__ == "__main__":
    main()
