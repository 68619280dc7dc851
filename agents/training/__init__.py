"""Population runs: settings, thresholds, the resumable member loop and its files.

The names below are imported on first use: the settings (:mod:`.config`) load no torch, so the
command line's flags and checks answer without it; :class:`PopulationRun` and
:func:`train_population` bring in torch when they are first touched.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..learn.lazy_exports import lazy_getattr

#: Public names and the submodule each lives in.
_EXPORTS = {
    "DEFAULT_THRESHOLDS": "thresholds",
    "PopulationConfig": "config",
    "PopulationRun": "run",
    "auto_threshold": "thresholds",
    "default_threshold": "thresholds",
    "member_seed": "seeds",
    "population_seed": "seeds",
    "train_population": "run",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_getattr(__name__, _EXPORTS, globals())


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from .config import PopulationConfig  # noqa: F401
    from .run import PopulationRun, train_population  # noqa: F401
    from .seeds import member_seed, population_seed  # noqa: F401
    from .thresholds import DEFAULT_THRESHOLDS, auto_threshold, default_threshold  # noqa: F401
