"""Deterministic evaluation of frozen policies, and the population's uniqueness figures."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ipd_zoo.core.constraint import ConstraintSpec
from ipd_zoo.core.distances import uniqueness_matrix
from ipd_zoo.core.gaussian import gaussian_rows
from ipd_zoo.core.metrics import get_metric
from ipd_zoo.envs.pipeline import uniqueness_to_peers
from ipd_zoo.envs.vector import SocialInfluenceVectorEnv, make_vector_task
from ipd_zoo.peers.states import MAX_STATES, StateSample

__all__ = ["Evaluation", "evaluate_policy", "evaluate_under_constraint", "evaluation_seed", "population_uniqueness", "mean_pairwise_uniqueness"]

#: Evaluation episodes are seeded apart from the training ones (a member's seed plus this).
EVALUATION_SEED_OFFSET = 10_000


def evaluation_seed(member_seed: int) -> int:
    """The seed of a member's deterministic evaluation, from its training seed (one rule everywhere).

    :param member_seed: the seed the member trained with (``metadata["seed"]`` in the store).
    """
    return EVALUATION_SEED_OFFSET + int(member_seed)


#: ``--select eval``'s episodes start here: never the seeds of the member's final evaluation.
SELECTION_SEED_OFFSET = 20_000


def selection_seed(member_seed: int) -> int:
    """The seed of the deterministic episodes ``--select eval`` picks a member's checkpoint by.

    :param member_seed: the seed the member trained with.
    """
    return SELECTION_SEED_OFFSET + int(member_seed)


@dataclass
class Evaluation:
    """What :func:`evaluate_policy` saw."""

    returns: np.ndarray  #: ``(episodes,)`` undiscounted task returns
    lengths: np.ndarray  #: ``(episodes,)``
    states: np.ndarray  #: ``(N, obs_dim)`` observations the policy visited (its rho)
    #: the states visited with their time steps (and ``qpos`` where the task has a MuJoCo
    #: simulator), evenly thinned: what a frozen member carries for the ``"state"`` metric
    sample: StateSample | None = None


def evaluate_policy(
    policy: Callable[[np.ndarray], np.ndarray],
    task: str,
    episodes: int = 10,
    seed: int = 0,
    max_states: int = 5000,
    physics_threads: int = 1,
) -> Evaluation:
    """Run ``episodes`` deterministic episodes of the plain task side by side.

    :param policy: maps raw observations ``(B, obs_dim)`` to actions (e.g. a FrozenMLP).
    :param max_states: keep at most this many visited states (evenly thinned), enough for
        a stable estimate of ``D^rho``.
    :param physics_threads: threads stepping the episodes' physics (the same numbers for any count).
    """
    envs = make_vector_task(task, episodes, keep_task_info=False, physics_threads=physics_threads)
    try:
        low, high = envs.single_action_space.low, envs.single_action_space.high
        obs, _ = envs.reset(seed=seed)
        running = np.ones(episodes, dtype=bool)
        returns = np.zeros(episodes)
        lengths = np.zeros(episodes, dtype=np.int64)
        states, steps, positions = [], [], []
        sims = [getattr(e.unwrapped, "data", None) for e in getattr(envs, "envs", ())]
        has_qpos = bool(sims) and all(hasattr(d, "qpos") for d in sims)
        while running.any():
            states.append(obs[running])
            steps.append(lengths[running])  # each running episode's time step, before this step
            if has_qpos:
                positions.append(np.stack([np.array(d.qpos) for d in sims])[running])
            actions = np.clip(policy(obs), low, high)
            obs, reward, terminated, truncated, _ = envs.step(actions)
            returns += reward * running
            lengths += running
            running &= ~(terminated | truncated)
    finally:
        envs.close()
    visited = np.concatenate(states)
    sample = StateSample.from_visits(
        visited, np.concatenate(steps), np.concatenate(positions) if has_qpos else None, min(max_states, MAX_STATES)
    ) if len(visited) >= 2 else None
    if len(visited) > max_states:
        visited = visited[np.linspace(0, len(visited) - 1, max_states).astype(np.int64)]
    return Evaluation(returns, lengths, visited, sample)


def evaluate_under_constraint(
    policy: Callable[[np.ndarray], np.ndarray],
    task: str,
    peers: Sequence[Callable],
    spec: ConstraintSpec,
    episodes: int = 3,
    seed: int = 0,
    physics_threads: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Run ``episodes`` deterministic episodes with ``peers`` watching under ``spec``'s constraint.

    The episodes are those a learner trains on, played by the mean action: an episode ends when
    the task ends it or when the constraint does, and its return is what it collected until then.
    A policy whose mean action stays close to a peer is cut here even if its sampled actions,
    which training sees, fall or wander off before the constraint binds.

    :param policy: a frozen policy (its ``action_std`` is what ``metric="w2"`` compares).
    :param peers: the frozen peers the member trained against.
    :param spec: the run's constraint.
    :returns: ``(returns, cut)``: each episode's return and whether the constraint ended it.
    """
    envs = SocialInfluenceVectorEnv(
        make_vector_task(task, episodes, keep_task_info=False, physics_threads=physics_threads), peers, constraint=spec
    )
    try:
        if envs.compares_gaussian and getattr(policy, "action_std", None) is None:
            raise ValueError(f"metric {spec.metric!r} compares Gaussian policies: the policy records no action_std")
        low, high = envs.single_action_space.low, envs.single_action_space.high
        obs, _ = envs.reset(seed=seed)
        running = np.ones(episodes, dtype=bool)
        returns = np.zeros(episodes)
        cut = np.zeros(episodes, dtype=bool)
        while running.any():
            mean = np.asarray(policy(obs), dtype=np.float64)
            compared = gaussian_rows(mean, policy.action_std) if envs.compares_gaussian else mean
            obs, reward, terminated, truncated, infos = envs.step(np.clip(mean, low, high), compared)
            returns += reward * running
            cut |= running & np.asarray(infos["constraint_terminated"], dtype=bool)
            running &= ~(terminated | truncated)
    finally:
        envs.close()
    return returns, cut


def population_uniqueness(policies: Sequence[Callable], states: Sequence[np.ndarray], metric: str = "l2") -> np.ndarray:
    """``(N, N)`` matrix: entry ``[i, j]`` is ``D^rho_i(policy_i, policy_j)`` on member i's states.

    :param policies: the members' policies.
    :param states: each member's own evaluation states.
    :param metric: the run's ``--metric`` (a registered metric's name). Under ``"state"`` entry
        ``[i, j]`` is the mean distance of member i's states to the states member j carries,
        measured by the envs' pipeline (``policies`` must carry their state samples).
    """
    if get_metric(metric).kind == "state":
        spec = ConstraintSpec(metric=metric)
        n = len(policies)
        out = np.zeros((n, n))
        for i, batch in enumerate(states):
            for j in range(n):
                if j != i:
                    out[i, j] = uniqueness_to_peers(policies[i], [policies[j]], batch, spec)
        return out
    return uniqueness_matrix(list(policies), list(states), metric=metric)


def mean_pairwise_uniqueness(matrix: np.ndarray) -> float:
    """Mean of the off-diagonal entries (``nan`` for fewer than two members)."""
    n = matrix.shape[0]
    if n < 2:
        return float("nan")
    return float(matrix[~np.eye(n, dtype=bool)].mean())
