"""Learners: a vectorised PPO and the population methods built on it (PPO, IPD, WSR, TNB).

* :mod:`agents.ppo` - the algorithm, with two hooks (reward streams, gradient step);
* :mod:`agents.methods` - the methods, one entry each;
* :mod:`agents.training` - population runs (settings, the resumable member loop, files);
* :mod:`agents.reporting` - evaluation, uniqueness figures and the run's summary;
* :mod:`agents.cli` - the ``train_population`` command.
"""

from .gradient_steps import bisector
from .methods import METHODS, Method, get_method
from .ppo import PPO, ActorCritic, PPOConfig
from .training import PopulationConfig, train_population

__all__ = [
    "METHODS",
    "PPO",
    "ActorCritic",
    "Method",
    "PPOConfig",
    "PopulationConfig",
    "bisector",
    "get_method",
    "train_population",
]
