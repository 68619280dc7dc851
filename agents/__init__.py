"""Learners: a vectorised PPO and the population methods built on it (PPO, IPD, WSR, TNB, ...).

The subpackages are floors; each imports only from the floors below it (``tests/test_layers.py``):

0. :mod:`agents.learn` - the algorithm: PPO, its loss, networks, Adam, normalisation, gradient steps;
1. :mod:`agents.methods` - the population methods, one file each, and their roles;
2. :mod:`agents.evaluation` - evaluating frozen policies and every measure of them (training uses it);
3. :mod:`agents.runs` - the files: run directory (the one owner of its names), checkpoints, metrics
   log, the writer's lock, a member's record, a grid of runs read back;
4. :mod:`agents.training` - population runs (settings, thresholds, the resumable member loop);
5. :mod:`agents.reporting` - the grid report: Table 1, figures, verdicts, renders;
   :mod:`agents.reproduction` - the paper's grid on Ray;
6. :mod:`agents.apps` - every command-line program and its argument helpers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .learn.lazy_exports import lazy_getattr

#: Public names and the submodule each lives in. Imported on first use, so that a command's
#: argument checks (and ``agents.apps.arguments``) answer before torch has loaded.
_EXPORTS = {
    "METHODS": "methods",
    "Method": "methods",
    "get_method": "methods",
    "PPO": "learn.ppo",
    "ActorCritic": "learn.actor_critic",
    "PPOConfig": "learn.ppo_config",
    "bisector": "learn.gradient_steps",
    "PopulationConfig": "training",
    "train_population": "training",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_getattr(__name__, _EXPORTS, globals())


if TYPE_CHECKING:  # for type checkers and IDEs: the same names, imported eagerly
    from .learn.gradient_steps import bisector  # noqa: F401
    from .methods import METHODS, Method, get_method  # noqa: F401
    from .learn.actor_critic import ActorCritic  # noqa: F401
    from .learn.ppo import PPO, PPOConfig  # noqa: F401
    from .training import PopulationConfig, train_population  # noqa: F401
