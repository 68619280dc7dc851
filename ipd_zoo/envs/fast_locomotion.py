"""Gymnasium's MuJoCo locomotion tasks with every copy's step done in one numpy pass.

A ``SyncVectorEnv`` step of Hopper-v5 passes each copy through three wrappers and the task's
own Python step (the healthy check, the observation, the reward's parts, an info dict), which
together cost about as much as MuJoCo's physics. :class:`FastSyncVectorEnv` runs MuJoCo on each
copy's ``MjData`` itself and computes the observations, rewards, terminations and truncations of
all copies at once, with the same floating-point operations as the task's ``step``, so that every
number it returns is the one ``SyncVectorEnv`` returns, bit for bit
(``tests/test_fast_locomotion.py`` checks it on long random action sequences, every task and
non-default settings). Resets, first, automatic (``SAME_STEP``) or masked, go through each copy's
own wrapped ``reset``: the random streams stay the task's.

The fast path is taken only where it is known to be exact, otherwise the copies step as in
``SyncVectorEnv`` (:func:`fast_step_plan` says which): Gymnasium's own ``Hopper``,
``Walker2d`` and ``HalfCheetah`` classes (the v5 ids), no render mode, the wrappers of
``gymnasium.make`` (``TimeLimit``, ``OrderEnforcing``, ``PassiveEnvChecker``, each optional) and,
on top, :class:`DropStepInfo` (:func:`~ipd_zoo.envs.vector.make_vector_task`'s
``keep_task_info=False``: the fast path does not build the task's per-step info). What it leaves
out: ``PassiveEnvChecker``'s checks of the first step (warnings only). It is taken only under the
Gymnasium releases whose task code the tests have compared it with (:data:`VERIFIED_GYMNASIUM`): a
later release may change a task's step, and then the usual step is the right one until the tests
have been run against it and the release added.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, TimeLimit

__all__ = ["DropStepInfo", "FastSyncVectorEnv", "FastStepPlan", "VERIFIED_GYMNASIUM", "fast_step_plan",
           "sync_vector_env", "task_plan", "MAKE_WRAPPERS", "wrapper_chain", "only_make_wrappers"]

#: Gymnasium releases (major.minor) whose Hopper, Walker2d and HalfCheetah v5 steps the fast path
#: reproduces, as ``tests/test_fast_locomotion.py`` checked (the lock's release).
VERIFIED_GYMNASIUM = ("1.4",)


class DropStepInfo(gym.Wrapper):
    """Return an empty info from ``step``: merging per-env info dicts costs ~20 us per env-step."""

    def step(self, action):
        obs, reward, terminated, truncated, _ = self.env.step(action)
        return obs, reward, terminated, truncated, {}


def sync_vector_env(env_fns: Sequence[Callable[[], gym.Env]], fast_step: bool = True,
                    physics_threads: int = 1) -> gym.vector.SyncVectorEnv:
    """The copies in one process, ``SAME_STEP`` autoreset; with ``fast_step`` a
    :class:`FastSyncVectorEnv`, which takes the fast path where it is exact and steps the
    physics on ``physics_threads`` threads."""
    if fast_step:
        return FastSyncVectorEnv(env_fns, drop_info=DropStepInfo, physics_threads=physics_threads)
    return gym.vector.SyncVectorEnv(env_fns, autoreset_mode=AutoresetMode.SAME_STEP)


@dataclass(frozen=True)
class FastStepPlan:
    """What one copy's step computes, read from the task's own settings.

    :param first_obs_qpos: 1 when the observation leaves out ``qpos[0]`` (the x position), else 0.
    :param clip_qvel: the bound of the velocities in the observation (Hopper, Walker2d), or None.
    :param healthy_z: the open interval of ``qpos[1]`` a healthy body keeps, or None (no health).
    :param healthy_angle: the open interval of ``qpos[2]``, or None.
    :param healthy_state: the open interval of every entry of ``concat(qpos, qvel)[2:]`` (Hopper), or None.
    :param healthy_reward: the reward for a healthy step (0 without health).
    :param terminate_when_unhealthy: an unhealthy step ends the episode.
    :param forward_reward_weight: weight of the x velocity in the reward.
    :param ctrl_cost_weight: weight of the action's squared norm.
    """

    first_obs_qpos: int
    clip_qvel: float | None
    healthy_z: tuple[float, float] | None
    healthy_angle: tuple[float, float] | None
    healthy_state: tuple[float, float] | None
    healthy_reward: float
    terminate_when_unhealthy: bool
    forward_reward_weight: float
    ctrl_cost_weight: float


def _task_classes() -> dict[type, str]:
    from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
    from gymnasium.envs.mujoco.hopper_v5 import HopperEnv
    from gymnasium.envs.mujoco.walker2d_v5 import Walker2dEnv

    return {HopperEnv: "hopper", Walker2dEnv: "walker", HalfCheetahEnv: "cheetah"}


#: The wrappers ``gymnasium.make`` may put above a task, outermost first (each optional).
MAKE_WRAPPERS = (TimeLimit, OrderEnforcing, PassiveEnvChecker)


def wrapper_chain(env: gym.Env) -> list[gym.Wrapper]:
    """The wrappers above the task, outermost first."""
    chain = []
    while isinstance(env, gym.Wrapper):
        chain.append(env)
        env = env.env
    return chain


def only_make_wrappers(chain: Sequence[gym.Wrapper]) -> bool:
    """Whether ``chain`` holds only ``gymnasium.make``'s wrappers, each once, in its order."""
    kinds = [type(w) for w in chain]
    return kinds == [k for k in MAKE_WRAPPERS if k in kinds]


def _wrappers(env: gym.Env, drop_info: type | None) -> tuple[list[gym.Wrapper], bool]:
    """The wrappers above the task, outermost first, and whether they are all ones the fast path knows."""
    chain = wrapper_chain(env)
    if drop_info is None or not chain or type(chain[0]) is not drop_info:
        return chain, False  # the task's step info is kept: only the task's own step builds it
    return chain, only_make_wrappers(chain[1:])  # else an unknown wrapper, a repeated one or another order


def fast_step_plan(env: gym.Env, drop_info: type | None = None) -> FastStepPlan | None:
    """How :class:`FastSyncVectorEnv` steps ``env``, or None where it must step it the usual way.

    :param env: one copy of the task, as the vector env holds it.
    :param drop_info: the wrapper type that drops the step's info (the outermost one); without
        it the task's info is kept and only the usual step gives it.
    """
    _, known = _wrappers(env, drop_info)
    if not known or getattr(env.unwrapped, "render_mode", None) is not None:
        return None
    return task_plan(env)


def task_plan(env: gym.Env) -> FastStepPlan | None:
    """The plan of ``env``'s task (:class:`FastStepPlan`), or None where no fast step reproduces it:
    a Gymnasium release the tests have not compared (:data:`VERIFIED_GYMNASIUM`), a task other than
    Gymnasium's own Hopper, Walker2d or HalfCheetah class, or observations that are not float64.
    The wrappers above the task are the caller's to check.

    :param env: the task, wrapped or not.
    """
    if ".".join(gym.__version__.split(".")[:2]) not in VERIFIED_GYMNASIUM:
        return None
    task = env.unwrapped
    kind = _task_classes().get(type(task))
    if kind is None or env.observation_space.dtype != np.float64:  # built from MuJoCo's float64 state
        return None
    if kind == "cheetah":
        return FastStepPlan(
            first_obs_qpos=int(task._exclude_current_positions_from_observation), clip_qvel=None,
            healthy_z=None, healthy_angle=None, healthy_state=None, healthy_reward=0.0,
            terminate_when_unhealthy=False, forward_reward_weight=task._forward_reward_weight,
            ctrl_cost_weight=task._ctrl_cost_weight)
    return FastStepPlan(
        first_obs_qpos=int(task._exclude_current_positions_from_observation), clip_qvel=10.0,
        healthy_z=tuple(task._healthy_z_range), healthy_angle=tuple(task._healthy_angle_range),
        healthy_state=tuple(task._healthy_state_range) if kind == "hopper" else None,
        healthy_reward=task._healthy_reward, terminate_when_unhealthy=task._terminate_when_unhealthy,
        forward_reward_weight=task._forward_reward_weight, ctrl_cost_weight=task._ctrl_cost_weight)


class FastSyncVectorEnv(gym.vector.SyncVectorEnv):
    """A ``SyncVectorEnv`` in ``SAME_STEP`` autoreset mode whose ``step`` takes the fast path
    where :func:`fast_step_plan` allows it (:attr:`fast` says whether it does).

    On the fast path MuJoCo may step the copies on several threads (``physics_threads``): each
    thread advances its own contiguous share of the copies, and ``mj_step`` releases Python's
    lock, so two threads run the physics about 1.8-1.9x as fast as one on two free cores. Each
    copy's arithmetic is the same whichever thread runs it, so the results are the same bit for
    bit for any thread count. More threads than free cores only adds switching: a run that shares
    its cores with others (a grid's populations) keeps one.

    :param env_fns: one factory per copy (all the same task).
    :param drop_info: the wrapper type the factories put outermost to drop the step's info.
    :param physics_threads: threads that step the copies' physics on the fast path (at most one per
        copy; the usual step ignores it).
    """

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], drop_info: type | None = None,
                 physics_threads: int = 1):
        if int(physics_threads) != physics_threads or physics_threads < 1:
            raise ValueError(f"physics_threads must be a whole number >= 1, got {physics_threads!r}")
        super().__init__(env_fns, autoreset_mode=AutoresetMode.SAME_STEP)
        self.physics_threads = 1
        self._pool: ThreadPoolExecutor | None = None
        plans = [fast_step_plan(env, drop_info) for env in self.envs]
        self._plan = plans[0] if all(p is not None and p == plans[0] for p in plans) else None
        self.fast = self._plan is not None
        if not self.fast:
            return
        tasks = [env.unwrapped for env in self.envs]
        self._model = tasks[0].model
        if any(t.frame_skip != tasks[0].frame_skip or t.dt != tasks[0].dt for t in tasks):
            self._plan, self.fast = None, False
            return
        self._models = [t.model for t in tasks]
        self._datas = [t.data for t in tasks]
        self._frame_skip = tasks[0].frame_skip
        self._dt = tasks[0].dt
        self._limits = [next((w for w in _wrappers(env, drop_info)[0] if isinstance(w, TimeLimit)), None)
                        for env in self.envs]
        self._ready = False
        k, nq, nv = self.num_envs, self._model.nq, self._model.nv
        self._qpos = np.empty((k, nq))
        self._qvel = np.empty((k, nv))
        self._x_before = np.empty(k)
        self.physics_threads = min(int(physics_threads), k)
        bounds = np.linspace(0, k, self.physics_threads + 1).round().astype(int)
        self._shares = [(int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:])]
        if self.physics_threads > 1:
            self._pool = ThreadPoolExecutor(self.physics_threads - 1, thread_name_prefix="ipd-zoo-physics")

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        result = super().reset(seed=seed, options=options)
        if self.fast:
            self._ready = True
        return result

    def step(self, actions: Any):
        if not self.fast:
            return super().step(actions)
        actions = np.asarray(actions)
        if actions.shape != (self.num_envs, self._model.nu):
            return super().step(actions)  # the task's own step names the mismatch
        if not self._ready:
            raise gym.error.ResetNeeded("Cannot call env.step() before calling env.reset()")
        plan, qpos, qvel = self._plan, self._qpos, self._qvel
        first, *others = self._shares
        pending = [self._pool.submit(self._advance, actions, lo, hi) for lo, hi in others] if others else []
        try:
            self._advance(actions, *first)
        finally:  # no thread may still step a copy once this returns, error or not
            for job in pending:
                job.exception()
        for job in pending:
            job.result()  # re-raises a share's error here
        truncated = np.zeros(self.num_envs, dtype=bool)
        for i, limit in enumerate(self._limits):
            if limit is not None:  # TimeLimit's own counter, so that the wrapper stays in step
                limit._elapsed_steps += 1
                truncated[i] = limit._elapsed_steps >= limit._max_episode_steps
        velocity = qvel if plan.clip_qvel is None else np.clip(qvel, -plan.clip_qvel, plan.clip_qvel)
        obs = np.concatenate((qpos[:, plan.first_obs_qpos:], velocity), axis=1)
        x_velocity = (qpos[:, 0] - self._x_before) / self._dt
        healthy = self._healthy(qpos, qvel)
        # The task's _get_rew, term by term and in its order (float32 actions give a float32 cost).
        rewards = plan.forward_reward_weight * x_velocity
        if healthy is not None:
            rewards = rewards + healthy * plan.healthy_reward
        rewards = rewards - plan.ctrl_cost_weight * np.sum(np.square(actions), axis=1)
        if healthy is not None and plan.terminate_when_unhealthy:
            terminated = ~healthy
        else:
            terminated = np.zeros(self.num_envs, dtype=bool)
        infos: dict[str, Any] = {}
        for i in np.flatnonzero(terminated | truncated):
            i = int(i)
            infos = self._add_info(infos, {"final_obs": obs[i].copy(), "final_info": {}}, i)
            obs[i], reset_info = self.envs[i].reset()
            infos = self._add_info(infos, reset_info, i)
        # The parent's buffers, which its masked reset and its other methods read.
        kept = obs.copy()
        self._env_obs = list(kept)
        self._observations = kept
        self._rewards[:] = rewards
        self._terminations[:] = terminated
        self._truncations[:] = truncated
        return obs, rewards, terminated, truncated, infos

    def _advance(self, actions: np.ndarray, lo: int, hi: int) -> None:
        """Step copies ``lo..hi-1``'s physics as ``MujocoEnv.do_simulation`` does; record their state."""
        for i in range(lo, hi):
            model, data = self._models[i], self._datas[i]
            self._x_before[i] = data.qpos[0]
            data.ctrl[:] = actions[i]
            mujoco.mj_step(model, data, nstep=self._frame_skip)
            mujoco.mj_rnePostConstraint(model, data)
            self._qpos[i] = data.qpos
            self._qvel[i] = data.qvel

    def close_extras(self, **kwargs: Any) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        super().close_extras(**kwargs)

    def _healthy(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray | None:
        """Each copy's ``is_healthy``, or None for a task without one."""
        plan = self._plan
        if plan.healthy_z is None:
            return None
        z, angle = qpos[:, 1], qpos[:, 2]
        healthy = (plan.healthy_z[0] < z) & (z < plan.healthy_z[1])
        healthy &= (plan.healthy_angle[0] < angle) & (angle < plan.healthy_angle[1])
        if plan.healthy_state is not None:
            low, high = plan.healthy_state
            state = np.concatenate((qpos, qvel), axis=1)[:, 2:]
            healthy &= np.all((low < state) & (state < high), axis=1)
        return healthy
