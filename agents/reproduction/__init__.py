"""The paper's experiment as a grid of population runs on Ray (``ipd-reproduce``).

* :mod:`.grid` - tasks x methods (x sweep cells), budgets and presets, ``grid.json``;
* :mod:`.runner` - one Ray task per population, resumable and retried;
* :mod:`.status_board` - status lines read from each population's ``metrics.csv``;
* :mod:`agents.apps.reproduce` - the command line; :mod:`agents.runs.locks` - one writer per
  population directory (``flock``).

The names below are imported on first use (the runner brings in torch, Ray only when a grid
runs: the ``grid`` extra), so ``ipd-reproduce --help`` and its checks need neither.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..learn.lazy_exports import lazy_getattr

#: Public names and the submodule each lives in.
_EXPORTS = {
    "PAPER_BUDGETS": "grid",
    "PRESETS": "grid",
    "Grid": "grid",
    "GridError": "grid",
    "GridRun": "runner",
    "Preset": "grid",
    "RayOptions": "runner",
    "SetupError": "runner",
    "population_finished": "runner",
    "resolve_grid": "grid",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_getattr(__name__, _EXPORTS, globals())


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from .grid import PAPER_BUDGETS, PRESETS, Grid, GridError, Preset, resolve_grid  # noqa: F401
    from .runner import GridRun, RayOptions, SetupError, population_finished  # noqa: F401
