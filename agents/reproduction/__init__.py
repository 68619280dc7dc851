"""The paper's experiment as a grid of population runs on Ray (``ipd-reproduce``).

* :mod:`.grid` - tasks x methods, budgets and presets, ``grid.json``;
* :mod:`.runner` - one Ray task per population, resumable and retried;
* :mod:`.locks` - one writer per population directory (``flock``);
* :mod:`.progress` - status lines read from each population's ``metrics.csv``;
* :mod:`.cli` - the command line.

Ray is imported only when a grid runs (the ``grid`` extra).
"""

from .grid import BASELINE, PAPER_BUDGETS, PRESETS, Grid, GridError, Preset, resolve_grid
from .locks import DirectoryLock, LockedError
from .runner import GridRun, RayOptions, SetupError, population_finished

__all__ = [
    "BASELINE",
    "PAPER_BUDGETS",
    "PRESETS",
    "DirectoryLock",
    "Grid",
    "GridError",
    "GridRun",
    "LockedError",
    "Preset",
    "RayOptions",
    "SetupError",
    "population_finished",
    "resolve_grid",
]
