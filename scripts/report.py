"""Write the report of a grid of population runs: Table 1, the paper's figures and motion strips.

    .venv/bin/python scripts/report.py runs/repro --out runs/repro/report

The same program is installed as ``ipd-report``; ``--help`` lists the flags. The work is done
by :mod:`agents.reporting.report` (numbers and text) and :mod:`agents.reporting.figures`.
"""

from __future__ import annotations

from agents.apps.report import main

if __name__ == "__main__":
    main()
