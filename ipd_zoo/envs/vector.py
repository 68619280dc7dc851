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
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from ..core.constraint import ConstraintSpec
from ..peers import ExternalPeer
from .checks import as_array, check_box_action, check_discrete_action, one_hot, refuse_unexpected, resolve_spec
from .infos import vector_infos
from .learner_action import LearnerActionSource
from .pipeline import StepPipeline, check_action_space, resolve_peers
from .fast_locomotion import DropStepInfo, sync_vector_env
from .split_vector import SplitVectorEnv
from ..tasks import make_task

__all__ = ["SocialInfluenceVectorEnv", "make_vector_task"]


def make_vector_task(
    task: Any,
    num_envs: int,
    *,
    vectorization: str = "sync",
    workers: int = 2,
    keep_task_info: bool = True,
    fast_step: bool = True,
    physics_threads: int = 1,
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
    :param fast_step: without the task's info, step Gymnasium's Hopper, Walker2d and HalfCheetah
        copies in one numpy pass (:class:`~ipd_zoo.envs.fast_locomotion.FastSyncVectorEnv`: the
        same numbers, bit for bit, at about half the step's Python cost); ``False`` steps each copy
        through its wrappers as ``SyncVectorEnv`` does. Other tasks always step that way.
    :param physics_threads: ``"sync"`` with the fast step: threads that step the copies' MuJoCo
        physics side by side (same numbers for any count; worth it only on free cores, see
        :class:`~ipd_zoo.envs.fast_locomotion.FastSyncVectorEnv`). Otherwise ignored.
    """
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")

    fns = [partial(_make_copy, task, keep_task_info, task_kwargs)] * num_envs  # picklable for workers
    if vectorization == "sync":
        return sync_vector_env(fns, fast_step, physics_threads)
    if vectorization == "split":
        return SplitVectorEnv(fns, workers=min(workers, num_envs), fast_step=fast_step)
    if vectorization == "async":
        return gym.vector.AsyncVectorEnv(fns, autoreset_mode=AutoresetMode.SAME_STEP)
    raise ValueError(f"unknown vectorization {vectorization!r}; expected 'sync', 'split' or 'async'")


def _make_copy(task: Any, keep_task_info: bool, task_kwargs: dict) -> gym.Env:
    made = make_task(task, **task_kwargs)
    return made if keep_task_info else DropStepInfo(made)


class SocialInfluenceVectorEnv(gym.vector.VectorEnv):
    """A vector env of the task, with the peers and the constraint applied to all copies.

    ======================  ====================================================================
    argument                meaning
    ======================  ====================================================================
    ``envs``                a Gymnasium vector env of the plain task in ``SAME_STEP`` autoreset
                            mode (see :func:`make_vector_task`)
    ``peers``               frozen peers (as for :class:`~ipd_zoo.envs.parallel.SocialInfluenceEnv`,
                            a store path included; no ``ExternalPeer``)
    ``constraint``          a :class:`~ipd_zoo.core.constraint.ConstraintSpec` (every setting)
    ``threshold``           ``r0`` alone, short for ``constraint=ConstraintSpec(threshold=r0)``
    ``learner_policy``      ``fn(obs) -> deterministic actions``, ``(K, obs_dim) -> (K, A)``, called
                            on ``s_t``; or ``"executed"`` to compare the executed actions on purpose
    ======================  ====================================================================

    ``enforce=False`` still measures uniqueness and votes but never terminates (the
    reward-shaping baselines WSR and TNB). The learner's deterministic actions are found as in
    the single env: ``step(actions, deterministic_actions)``, :meth:`set_deterministic_actions`
    (reachable through Gymnasium's vector wrappers with ``.unwrapped``), ``learner_policy``, else
    the executed actions with a one-time warning. With ``metric="w2"`` the deterministic
    actions are the learner's Gaussians, ``[mean, std]`` rows ``(K, 2 A)``.

    ``infos`` adds the arrays of :data:`ipd_zoo.envs.infos.VECTOR_KEYS`. An episode the
    constraint ended is autoreset like one the task ended: its last observation is in
    ``infos["final_obs"]`` and its step's figures in ``infos["final_info"]`` (masked by
    ``"_final_obs"`` / ``"_final_info"``).
    """

    def __init__(
        self,
        envs: gym.vector.VectorEnv,
        peers: Sequence[Any] | str = (),
        *,
        constraint: ConstraintSpec | None = None,
        threshold: float | None = None,
        learner_policy: Callable[[np.ndarray], Any] | str | None = None,
        **unexpected: Any,
    ):
        refuse_unexpected(type(self).__name__, unexpected, threshold)  # start_step=...: name the spec to write
        mode = envs.metadata.get("autoreset_mode")
        if mode is not None and mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"the vector env must use AutoresetMode.SAME_STEP, got {mode}")
        task_id = getattr(getattr(envs, "spec", None), "id", None)
        peers = resolve_peers(peers, task_id)
        if any(isinstance(p, ExternalPeer) for p in peers):
            raise ValueError("the vector env needs every peer held by the env (no ExternalPeer)")
        spec = resolve_spec(peers, constraint, threshold)
        self.envs = envs
        self.num_envs = envs.num_envs
        self.single_observation_space = envs.single_observation_space
        self.single_action_space = envs.single_action_space
        self.observation_space = envs.observation_space
        self.action_space = envs.action_space
        self.metadata = dict(getattr(envs, "metadata", {}) or {}, autoreset_mode=AutoresetMode.SAME_STEP)
        self.render_mode = getattr(envs, "render_mode", None)
        self.spec = getattr(envs, "spec", None)
        self.obs_dim = int(self.single_observation_space.shape[0])
        self.discrete, self.act_dim = check_action_space(self.single_action_space)
        self._pipeline = StepPipeline(
            peers, spec, obs_dim=self.obs_dim, action_space=self.single_action_space, num_envs=self.num_envs
        )
        self.constraint_spec = spec
        #: the per-episode bookkeeping (:class:`~ipd_zoo.core.constraint.UniquenessConstraint`)
        self.constraint = self._pipeline.constraint
        self.metric = self._pipeline.metric
        #: the metric compares Gaussian policies (``w2``): deterministic actions are ``[mean, std]`` rows
        self.compares_gaussian = self._pipeline.gaussian
        self.enforce = spec.enforce
        self.peers = self._pipeline.peers
        self.num_peers = len(peers)
        self._learner_action = LearnerActionSource(
            learner_policy,
            self._pipeline.action_peers,  # 0 under the state metric: no deterministic action needed
            discrete=self.discrete,
            shape=(self.num_envs, self._pipeline.compare_dim),  # [mean, std] rows with w2
            batched=True,
            gaussian=self._pipeline.gaussian,
        )
        self._obs: np.ndarray | None = None

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        obs, infos = self.envs.reset(seed=seed, options=options)
        self._pipeline.reset()
        self._learner_action.pending = None
        self._obs = np.array(obs, copy=True)
        return obs, infos

    def set_deterministic_actions(self, actions: Any) -> None:
        """The learner's deterministic actions ``(K, A)`` for the next ``step`` (then forgotten)."""
        self._learner_action.set_pending(actions)

    def set_learner_policy(self, policy: Callable[[np.ndarray], Any] | str | None) -> None:
        """``policy(obs) -> deterministic actions``, ``(K, obs_dim) -> (K, A)``, called on ``s_t``."""
        self._learner_action.set_policy(policy)

    def step(self, actions: np.ndarray, deterministic_actions: np.ndarray | None = None):
        """Step all copies. ``deterministic_actions`` (see the class doc) is what is compared."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        actions = as_array(actions, "actions")  # converted once: the checked array is what steps
        executed = self._check_actions(actions)
        mu = self._learner_action.compare(executed, self._obs, deterministic_actions)
        measured = self._pipeline.measure(self._obs, mu)  # may refuse the step; changes nothing
        obs, rewards, task_terminated, truncated, infos = self.envs.step(actions)
        result = self._pipeline.decide(measured)  # counted only once the copies have stepped
        self._learner_action.pending = None
        fired = result.terminated
        terminated = task_terminated | fired
        # count_nonzero is the cheapest "any" on a small bool array; most steps end nothing, and
        # resetting no episode would still cost masked writes and re-arm the start-step masking.
        if np.count_nonzero(fired):
            restart = fired & ~(task_terminated | truncated)
            if np.count_nonzero(restart):
                obs = self._restart(obs, restart, infos, result, task_terminated)
        ended = terminated | truncated
        if np.count_nonzero(ended):
            self._pipeline.reset(ended)
        self._obs = np.array(obs, copy=True)
        vector_infos(infos, result, task_terminated)
        return obs, rewards, terminated, truncated, infos

    def _restart(self, obs, restart, infos, result, task_terminated) -> np.ndarray:
        """Autoreset the episodes only the constraint ended, as the task's own ends are."""
        k = self.num_envs
        if "final_obs" not in infos:
            infos["final_obs"] = np.empty(k, dtype=object)
            infos["_final_obs"] = np.zeros(k, dtype=bool)
        for i in np.flatnonzero(restart):
            infos["final_obs"][i] = obs[i].copy()
        infos["_final_obs"] = infos["_final_obs"] | restart
        final_info = infos.get("final_info", {})
        figures = vector_infos({}, result, task_terminated)
        for i in np.flatnonzero(restart):
            final_info = self._add_info(final_info, {key: value[i] for key, value in figures.items()}, int(i))
        infos["final_info"] = final_info
        infos["_final_info"] = infos.get("_final_info", np.zeros(k, dtype=bool)) | restart
        new_obs, _ = self.envs.reset(options={"reset_mask": restart})
        return np.where(restart[:, None], new_obs, obs)

    def _check_actions(self, actions: np.ndarray) -> np.ndarray:
        k = self.num_envs
        if self.discrete:
            return one_hot(check_discrete_action(actions, self.act_dim, (k,), "actions"), self.act_dim)
        return check_box_action(actions, (k, self.act_dim), "actions")

    def render(self):
        return self.envs.render()

    def close_extras(self, **kwargs: Any) -> None:
        self.envs.close()
