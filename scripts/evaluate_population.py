"""Evaluate a population store: return and uniqueness of every member, optionally against a reference.

    .venv/bin/python scripts/evaluate_population.py runs/hopper-ipd/population \
        --reference runs/hopper-ppo/population --episodes 10

The same program is installed as ``ipd-evaluate``; ``--help`` lists the flags. The work is done
by :mod:`agents.reporting.evaluate_cli`.
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents.reporting.evaluate_cli import main  # noqa: E402

if __name__ == "__main__":
    main()
