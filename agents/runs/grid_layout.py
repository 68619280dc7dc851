"""Where a grid of population runs keeps its runs: the one layout ``ipd-reproduce`` writes and
the report reads.

    OUT/grid.json                     the grid's settings (:data:`GRID_FILE`)
    OUT/<task>/<method>/              one run directory (:class:`~agents.runs.run_dir.RunDirectory`)
    OUT/<cell>/<task>/<method>/       the same, per cell of a sweep (each cell reads as a grid)
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any, Sequence

__all__ = ["GRID_FILE", "population_directory", "sweep_cells"]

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


def _number_text(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def sweep_cells(
    thresholds: Sequence[float | str], start_steps: Sequence[int]
) -> list[tuple[str, float | str | None, int | None]]:
    """``(name, r0, tS)`` of every cell of a sweep, in the order the grid trains them.

    A cell's name lists only the swept settings: ``r0=0.6,tS=100`` when both are swept,
    ``r0=0.6`` when only r0 is (a single tS then applies to every cell and is returned with
    each). ``None`` stands for a setting with no value given.

    :param thresholds: the r0 values (two or more to sweep r0).
    :param start_steps: the start steps tS (two or more to sweep tS).
    """
    cells = []
    for r0, ts in itertools.product(thresholds or (None,), start_steps or (None,)):
        parts = ([f"r0={_number_text(r0)}"] if len(thresholds) > 1 else []) + (
            [f"tS={ts}"] if len(start_steps) > 1 else [])
        cells.append((",".join(parts), r0, ts))
    return cells
