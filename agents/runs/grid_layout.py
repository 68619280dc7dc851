"""Where a grid of population runs keeps its runs: the one layout ``ipd-reproduce`` writes and
the report reads.

    OUT/grid.json                     the grid's settings (:data:`GRID_FILE`)
    OUT/<task>/<method>/              one run directory (:class:`~agents.runs.run_dir.RunDirectory`)
    OUT/<cell>/<task>/<method>/       the same, per cell of a sweep (each cell reads as a grid)
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["GRID_FILE", "population_directory"]

#: The grid's settings file, at the top of the grid directory.
GRID_FILE = "grid.json"


def population_directory(out: Path | str, task: str, method: str, cell: str = "") -> Path:
    """``out/<task>/<method>``, or ``out/<cell>/<task>/<method>`` for a sweep cell.

    :param out: the grid directory.
    :param task: the Gymnasium id.
    :param method: the method's name.
    :param cell: the sweep cell (empty: none).
    """
    return Path(out, *([cell] if cell else []), task, method)
