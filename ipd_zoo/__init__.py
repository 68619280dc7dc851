"""ipd-zoo: populations of distinct policies by Interior Policy Differentiation.

The environment side of the project:

* :mod:`ipd_zoo.distances` - action distances, the population metric and uniqueness;
* :mod:`ipd_zoo.constraint` - running uniqueness, peer votes and termination rules;
* :mod:`ipd_zoo.peers` - frozen peers (any callable, torch modules, :class:`FrozenMLP`);
* :mod:`ipd_zoo.social_env` - the PettingZoo ``ParallelEnv`` (:func:`parallel_env`, :func:`env`);
* :mod:`ipd_zoo.single_agent` - a Gymnasium view of the learner for single-agent libraries;
* :mod:`ipd_zoo.vector` - the batched path for trainers (``K`` envs, one peer call per step);
* :mod:`ipd_zoo.split_vector` - task copies shared out over worker processes;
* :mod:`ipd_zoo.checker` - :func:`check_peer`, for peers brought from elsewhere;
* :mod:`ipd_zoo.population` - the on-disk population store (:mod:`ipd_zoo.atomic`: crash-safe writes).
"""

from .checker import check_peer
from .constraint import CONSTRAINTS, VOTE_RULES, UniquenessConstraint
from .distances import action_distance, population_distance, tv_distance, uniqueness, uniqueness_matrix
from .peers import FrozenMLP, PeerGroup, as_peer
from .population import Member, Population, PopulationError
from .single_agent import LearnerEnv, learner_env
from .social_env import LEARNER, ExternalPeer, SocialInfluenceEnv, env, parallel_env
from .split_vector import SplitVectorEnv
from .vector import SocialInfluenceVectorEnv, make_vector_task

__version__ = "0.1.0"

__all__ = [
    "CONSTRAINTS",
    "VOTE_RULES",
    "LEARNER",
    "ExternalPeer",
    "FrozenMLP",
    "LearnerEnv",
    "Member",
    "PeerGroup",
    "Population",
    "PopulationError",
    "SocialInfluenceEnv",
    "SocialInfluenceVectorEnv",
    "SplitVectorEnv",
    "UniquenessConstraint",
    "action_distance",
    "check_peer",
    "as_peer",
    "env",
    "learner_env",
    "make_vector_task",
    "parallel_env",
    "population_distance",
    "tv_distance",
    "uniqueness",
    "uniqueness_matrix",
]
