"""Film the members of a population store off-screen: a video each and a motion strip.

    .venv/bin/python scripts/watch.py runs/hopper-ipd/population --member 2

The same program is installed as ``ipd-watch``; ``--help`` lists the flags. The work is done
by :mod:`agents.apps.watch` and :mod:`agents.reporting.rendering`.
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents.apps.watch import main  # noqa: E402

if __name__ == "__main__":
    main()
