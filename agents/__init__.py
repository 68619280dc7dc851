"""Learners: a vectorised PPO and the population methods built on it (PPO, IPD, WSR, TNB).

* :mod:`agents.ppo` - the algorithm, with two hooks (reward streams, gradient step);
* :mod:`agents.methods` - the methods, one entry each;
* :mod:`agents.training` - population runs (settings, the resumable member loop, files);
* :mod:`agents.reporting` - evaluation, uniqueness figures and the run's summary;
* :mod:`agents.cli` - the ``train_population`` command.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

#: Public names and the submodule each lives in. Imported on first use, so that a command's
#: argument checks (and ``agents.arguments``) answer before torch has loaded.
_EXPORTS = {
    "METHODS": "methods",
    "Method": "methods",
    "get_method": "methods",
    "PPO": "ppo",
    "ActorCritic": "ppo",
    "PPOConfig": "ppo_config",
    "bisector": "gradient_steps",
    "PopulationConfig": "training",
    "train_population": "training",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f"module 'agents' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    globals()[name] = value  # once found, an ordinary attribute
    return value


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from .gradient_steps import bisector  # noqa: F401
    from .methods import METHODS, Method, get_method  # noqa: F401
    from .ppo import PPO, ActorCritic, PPOConfig  # noqa: F401
    from .training import PopulationConfig, train_population  # noqa: F401
