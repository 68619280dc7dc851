"""The uniqueness threshold r0 of a run: the paper's per-task value, a number, or measured ("auto")."""

from __future__ import annotations

from ipd_zoo.store.population import Population

from ..reporting.evaluation import evaluate_policy, mean_pairwise_uniqueness, population_uniqueness

__all__ = ["DEFAULT_THRESHOLDS", "FALLBACK_THRESHOLD", "default_threshold", "auto_threshold"]

#: The paper's thresholds for its networks (Appendix D), by task family.
DEFAULT_THRESHOLDS = {"Hopper": 0.6, "Walker2d": 1.1, "HalfCheetah": 1.3}
#: r0 for task families the paper did not train on.
FALLBACK_THRESHOLD = 0.5


def default_threshold(env_id: str) -> float:
    """The paper's threshold for the task family (0.6 Hopper, 1.1 Walker2d, 1.3 HalfCheetah; else 0.5).

    :param env_id: a Gymnasium id such as ``Hopper-v5``.
    """
    family = env_id.split("-")[0]
    return DEFAULT_THRESHOLDS.get(family, FALLBACK_THRESHOLD)


def auto_threshold(peers_store: Population, env_id: str, episodes: int = 3, seed: int = 0) -> float:
    """r0 = mean pairwise uniqueness of a (plain-PPO) population, on each member's own states.

    :param peers_store: the population to measure (at least two members).
    :param env_id: the task.
    :param episodes: deterministic episodes per member to collect its states.
    :param seed: member ``i`` is evaluated with ``seed + i``.
    """
    members = peers_store.members()
    if len(members) < 2:
        raise ValueError(f"--threshold auto needs at least 2 members in {peers_store.path}, found {len(members)}")
    policies = [m.policy for m in members]
    states = [evaluate_policy(p, env_id, episodes, seed=seed + i).states for i, p in enumerate(policies)]
    return mean_pairwise_uniqueness(population_uniqueness(policies, states))
