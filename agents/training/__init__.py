"""Population runs: settings, thresholds, the resumable member loop and its files.

The names below are imported on first use: the settings (:mod:`.config`) load no torch, so the
command line's flags and checks answer without it; :class:`PopulationRun` and
:func:`train_population` bring in torch when they are first touched.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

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


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value  # once found, an ordinary attribute
    return value


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from .config import PopulationConfig  # noqa: F401
    from .run import PopulationRun, train_population  # noqa: F401
    from .seeds import member_seed, population_seed  # noqa: F401
    from .thresholds import DEFAULT_THRESHOLDS, auto_threshold, default_threshold  # noqa: F401
