"""ipd-zoo: populations of distinct policies by Interior Policy Differentiation.

The environment side of the project, one subpackage a job:

* :mod:`ipd_zoo.core` - the metric registry (:func:`register_metric`), action distances,
  uniqueness, the constraint's spec and bookkeeping;
* :mod:`ipd_zoo.tasks` - building the task from a Gymnasium id or a factory;
* :mod:`ipd_zoo.peers` - frozen peers (:class:`FrozenMLP`, callables, torch modules,
  :class:`ExternalPeer`) and :func:`check_peer`;
* :mod:`ipd_zoo.envs` - the views: PettingZoo :func:`parallel_env` and :func:`env`, the
  single-agent :func:`learner_env`, and the batched :class:`SocialInfluenceVectorEnv`;
* :mod:`ipd_zoo.store` - the on-disk population store (:class:`Population`).

Each imports only the ones above it in this list (``tests/test_layers.py`` checks it), except
that the views read peers from a store: core <- tasks <- peers <- store <- envs.
"""

from .core import (
    CONSTRAINTS,
    ConstraintSpec,
    VOTE_RULES,
    Metric,
    UniquenessConstraint,
    action_distance,
    get_metric,
    metric_names,
    population_distance,
    register_metric,
    tv_distance,
    uniqueness,
    uniqueness_matrix,
    unregister_metric,
)
from .envs import (
    EXECUTED,
    LEARNER,
    LearnerEnv,
    SocialInfluenceAECEnv,
    SocialInfluenceEnv,
    SocialInfluenceVectorEnv,
    SplitVectorEnv,
    env,
    learner_env,
    make_vector_task,
    paired_action_space,
    parallel_env,
    register_learner_env,
)
from .peers import ExternalPeer, FrozenMLP, PeerGroup, StateSample, as_peer, check_peer
from .store import Member, Population, PopulationError

__version__ = "0.1.0"

__all__ = [
    "CONSTRAINTS",
    "ConstraintSpec",
    "EXECUTED",
    "VOTE_RULES",
    "LEARNER",
    "ExternalPeer",
    "FrozenMLP",
    "LearnerEnv",
    "Member",
    "Metric",
    "PeerGroup",
    "Population",
    "PopulationError",
    "SocialInfluenceAECEnv",
    "SocialInfluenceEnv",
    "SocialInfluenceVectorEnv",
    "SplitVectorEnv",
    "StateSample",
    "UniquenessConstraint",
    "action_distance",
    "check_peer",
    "as_peer",
    "env",
    "get_metric",
    "learner_env",
    "make_vector_task",
    "metric_names",
    "paired_action_space",
    "parallel_env",
    "register_learner_env",
    "register_metric",
    "population_distance",
    "tv_distance",
    "uniqueness",
    "uniqueness_matrix",
    "unregister_metric",
]
