"""The batched path for trainers: ``K`` copies of the task with one peer evaluation per step.

:class:`SocialInfluenceVectorEnv` steps a Gymnasium vector env of the plain task and applies
the same uniqueness constraint as :class:`~ipd_zoo.envs.parallel.SocialInfluenceEnv`, but for all
``K`` episodes at once: the peers see the ``(K, obs_dim)`` batch in a single call, and the
constraint's bookkeeping is one set of ``(K, M)`` array operations.

Autoreset follows Gymnasium's ``SAME_STEP`` mode: when an episode ends (by the task or by the
constraint) the returned observation is already the next episode's first one, and the last
observation is in ``infos["final_obs"]`` (masked by ``infos["_final_obs"]``).
"""

from __future__ import annotations

from functools import partial
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from ..core.constraint import ConstraintSpec, UniquenessConstraint, VoteRule
from ..core.distances import action_distance
from ..peers import PeerGroup
from .split_vector import SplitVectorEnv
from .tasks import make_task

__all__ = ["SocialInfluenceVectorEnv", "make_vector_task"]


class _DropStepInfo(gym.Wrapper):
    """Return an empty info from ``step``: merging per-env info dicts costs ~20 us per env-step."""

    def step(self, action):
        obs, reward, terminated, truncated, _ = self.env.step(action)
        return obs, reward, terminated, truncated, {}


def make_vector_task(
    task: Any,
    num_envs: int,
    *,
    vectorization: str = "sync",
    workers: int = 2,
    keep_task_info: bool = True,
    **task_kwargs: Any,
) -> gym.vector.VectorEnv:
    """``num_envs`` copies of the task in a ``SAME_STEP``-autoreset vector env.

    :param vectorization: ``"sync"`` (one process), ``"split"`` (the copies shared out over
        ``workers`` processes, see :class:`~ipd_zoo.split_vector.SplitVectorEnv`; uses several
        cores at one message per worker and step) or ``"async"`` (Gymnasium's one process per
        copy; its messages cost more than a MuJoCo step).
    :param workers: processes for ``"split"`` (the main one included).
    :param keep_task_info: keep the task's own ``step`` info (``x_velocity``, reward parts...);
        trainers that do not read it pass ``False`` to save the merging cost.
    """
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")

    fns = [partial(_make_copy, task, keep_task_info, task_kwargs)] * num_envs  # picklable for workers
    if vectorization == "sync":
        return gym.vector.SyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP)
    if vectorization == "split":
        return SplitVectorEnv(fns, workers=min(workers, num_envs))
    if vectorization == "async":
        return gym.vector.AsyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP)
    raise ValueError(f"unknown vectorization {vectorization!r}; expected 'sync', 'split' or 'async'")


def _make_copy(task: Any, keep_task_info: bool, task_kwargs: dict) -> gym.Env:
    made = make_task(task, **task_kwargs)
    return made if keep_task_info else _DropStepInfo(made)


class SocialInfluenceVectorEnv:
    """A vector env of the task, with the peers and the constraint applied to all copies.

    :param envs: a Gymnasium vector env of the plain task in ``SAME_STEP`` autoreset mode
        (see :func:`make_vector_task`).
    :param peers: frozen peers (anything :class:`~ipd_zoo.peers.PeerGroup` accepts).
    :param threshold, start_step, constraint, bound, vote_rule: as in
        :class:`~ipd_zoo.envs.parallel.SocialInfluenceEnv`.
    :param metric: ``"l2"`` or ``"l1"``.
    :param enforce: end episodes when the constraint fires (IPD). ``False`` still measures
        uniqueness and votes but never terminates (the reward-shaping baselines WSR and TNB).

    ``step(actions, deterministic_actions)`` returns the usual vector-env tuple; ``infos`` adds
    ``"uniqueness"`` ``(K,)``, ``"constraint_terminated"`` ``(K,)``, ``"constraint_violated"``
    ``(K,)`` (the rule fired, whether or not ``enforce`` ended the episode), ``"task_terminated"``
    ``(K,)``, ``"peer_distance"``, ``"peer_uniqueness"`` and ``"peer_vote"`` ``(K, M)``.
    """

    def __init__(
        self,
        envs: gym.vector.VectorEnv,
        peers: Sequence[Any] = (),
        *,
        constraint: ConstraintSpec | str | None = None,
        threshold: float | None = None,
        start_step: int | None = None,
        bound: float | None = None,
        metric: str | None = None,
        vote_rule: VoteRule | None = None,
        enforce: bool | None = None,
    ):
        spec = ConstraintSpec.resolve(
            constraint,
            threshold=threshold,
            start_step=start_step,
            bound=bound,
            metric=metric,
            vote_rule=vote_rule,
            enforce=enforce,
        )
        mode = envs.metadata.get("autoreset_mode")
        if mode is not None and mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"the vector env must use AutoresetMode.SAME_STEP, got {mode}")
        self.envs = envs
        self.num_envs = envs.num_envs
        self.single_observation_space = envs.single_observation_space
        self.single_action_space = envs.single_action_space
        if not isinstance(self.single_action_space, gym.spaces.Box):
            raise ValueError(f"the vector path needs a Box action space, got {self.single_action_space}")
        self.observation_space = envs.observation_space
        self.action_space = envs.action_space
        self.obs_dim = int(self.single_observation_space.shape[0])
        self.act_dim = int(self.single_action_space.shape[0])
        self.spec = spec
        self.metric = spec.metric
        self.enforce = spec.enforce
        self.peers = PeerGroup(peers, self.obs_dim, self.act_dim)
        self.num_peers = len(self.peers)
        self.constraint = UniquenessConstraint(spec, self.num_peers, num_envs=self.num_envs)
        self._obs: np.ndarray | None = None

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        obs, infos = self.envs.reset(seed=seed, options=options)
        self.constraint.reset()
        self._obs = obs
        return obs, infos

    def step(self, actions: np.ndarray, deterministic_actions: np.ndarray | None = None):
        """Step all copies. ``deterministic_actions`` (default: ``actions``) is what is compared."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        k = self.num_envs
        actions = np.asarray(actions)
        mu = actions if deterministic_actions is None else np.asarray(deterministic_actions)
        for name, array in (("actions", actions), ("deterministic_actions", mu)):
            if array.shape != (k, self.act_dim):
                raise ValueError(f"{name} has shape {array.shape}, expected {(k, self.act_dim)}")
            if not np.isfinite(array).all():
                raise ValueError(f"{name} contains NaN or infinite values")

        if self.num_peers:
            peer_actions = self.peers(self._obs)  # (M, K, A) on s_t
            distances = action_distance(peer_actions, mu, self.metric).T  # (K, M)
        else:
            distances = np.zeros((k, 0))

        obs, rewards, task_terminated, truncated, infos = self.envs.step(actions)
        decided = self.constraint.step(distances)
        fired = decided.terminated.copy() if self.enforce else np.zeros(k, dtype=bool)
        terminated = task_terminated | fired

        # Episodes the constraint ended but the task did not: reset them here.
        restart = fired & ~(task_terminated | truncated)
        if restart.any():
            final_obs = infos.get("final_obs")
            if final_obs is None:
                final_obs = np.empty(k, dtype=object)
                infos["final_obs"] = final_obs
                infos["_final_obs"] = np.zeros(k, dtype=bool)
            for i in np.flatnonzero(restart):
                final_obs[i] = obs[i].copy()
            infos["_final_obs"] = infos["_final_obs"] | restart
            new_obs, _ = self.envs.reset(options={"reset_mask": restart})
            obs = np.where(restart[:, None], new_obs, obs)
        self.constraint.reset(terminated | truncated)
        self._obs = obs

        infos["uniqueness"] = decided.uniqueness.copy()
        infos["constraint_terminated"] = fired.copy()
        infos["constraint_violated"] = decided.terminated.copy()  # fired, enforced or not
        infos["task_terminated"] = task_terminated
        infos["peer_distance"] = distances
        infos["peer_uniqueness"] = decided.peer_uniqueness.copy()
        infos["peer_vote"] = decided.votes.copy()
        return obs, rewards, terminated, truncated, infos

    def close(self) -> None:
        self.envs.close()
