"""Markdown table of finished population runs (for benchmarks/RESULTS.md).

    .venv/bin/python scripts/summarise_runs.py runs/quality/hopper runs/quality/walker ...

The same program is installed as ``ipd-summarise``; ``--help`` lists the flags. The work is
done by :mod:`agents.apps.summarise`.
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents.apps.summarise import main  # noqa: E402

if __name__ == "__main__":
    main()
