"""One copy of a MuJoCo locomotion task, stepped without the Python layers around its physics.

The single-copy counterpart of :class:`~ipd_zoo.envs.fast_locomotion.FastSyncVectorEnv`, for the
views that step one task (the ``ParallelEnv``, the AEC env, the learner-only Gymnasium env). A
Hopper-v5 step through ``gymnasium.make``'s wrappers spends about as long in Python (three
wrappers, ``do_simulation``'s checks, ``is_healthy`` computed twice, ``state_vector``, the
observation's copies) as MuJoCo spends on the physics. :class:`FastTaskStep` runs MuJoCo itself
and computes the observation, the reward, the termination, the truncation and the task's info
with the task's own expressions, in its order and on the same types, so that every value it
returns is the one the task returns, bit for bit and type for type
(``tests/test_fast_task.py`` compares them on long random action sequences, every task and
non-default settings).

It takes the fast path only where that is known to be exact, and otherwise passes the step on
to the task as usual: Gymnasium's own Hopper, Walker2d and HalfCheetah classes under the releases
the tests have compared (:func:`~ipd_zoo.envs.fast_locomotion.task_plan`), the wrappers of
``gymnasium.make`` only (``TimeLimit``, ``OrderEnforcing``, ``PassiveEnvChecker``, each optional,
in that order), no ``"human"`` rendering, an action of the task's shape, and only once
``PassiveEnvChecker`` has made its checks of the first two steps (its warnings are kept).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, TimeLimit

from .fast_locomotion import only_make_wrappers, task_plan, wrapper_chain

__all__ = ["FastTaskStep", "fast_task"]

class FastTaskStep(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """``env`` with its ``step`` done by :mod:`ipd_zoo.envs.fast_task`'s fast path where it is
    exact (:attr:`fast` says whether it can be); everything else is ``env``'s own.

    Every setting the step uses (the physics, ``frame_skip``, the reward weights, the healthy ranges)
    is read from the task at each step, so a task changed after construction, or rebuilt by a copy
    or by unpickling, steps as itself.

    :param env: one task as ``gymnasium.make`` builds it.
    """

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)  # the spec can still rebuild the env
        super().__init__(env)
        chain = wrapper_chain(env)
        task = env.unwrapped
        known = only_make_wrappers(chain) and getattr(task, "render_mode", None) != "human"
        plan = task_plan(env) if known else None
        self.fast = plan is not None
        if plan is None:
            return
        # Only what a task's class fixes is kept (which of the three it is), and the task itself: a copy
        # or an unpickled wrapper refers to the copied task, whose physics may be new objects.
        self._task = task
        self._kind = "cheetah" if plan.healthy_z is None else ("hopper" if plan.healthy_state is not None else "walker")
        self._limit = next((w for w in chain if isinstance(w, TimeLimit)), None)
        self._order = next((w for w in chain if isinstance(w, OrderEnforcing)), None)
        self._checker = next((w for w in chain if isinstance(w, PassiveEnvChecker)), None)

    def _usual(self) -> bool:
        """Whether this step must go through the task's own wrappers."""
        if self._order is not None and not self._order._has_reset:
            return True  # OrderEnforcing names the missing reset
        checker = self._checker
        return checker is not None and not (checker.checked_step and checker.checked_data_reuse)

    def step(self, action: Any):
        if not self.fast or np.shape(action) != (self._task.model.nu,) or self._usual():
            return self.env.step(action)
        # MujocoEnv.do_simulation, then the task's step, expression for expression.
        task = self._task
        model, data = task.model, task.data
        x_position_before = data.qpos[0]
        data.ctrl[:] = action
        mujoco.mj_step(model, data, nstep=task.frame_skip)
        mujoco.mj_rnePostConstraint(model, data)
        qpos, qvel = data.qpos, data.qvel
        x_position_after = qpos[0]
        x_velocity = (x_position_after - x_position_before) / task.dt
        first = 1 if task._exclude_current_positions_from_observation else 0
        forward_reward = task._forward_reward_weight * x_velocity
        ctrl_cost = task._ctrl_cost_weight * np.sum(np.square(action))
        if self._kind == "cheetah":
            observation = np.concatenate((qpos[first:], qvel))
            reward = forward_reward - ctrl_cost
            terminated = False
            info = {"x_position": x_position_after, "x_velocity": x_velocity,
                    "reward_forward": forward_reward, "reward_ctrl": -ctrl_cost}
        else:
            observation = np.concatenate((qpos[first:], np.clip(qvel, -10, 10)))
            is_healthy = self._is_healthy(task, qpos, qvel)
            healthy_reward = is_healthy * task._healthy_reward
            reward = (forward_reward + healthy_reward) - ctrl_cost
            terminated = (not is_healthy) and task._terminate_when_unhealthy
            info = {"x_position": x_position_after, "z_distance_from_origin": qpos[1] - task.init_qpos[1],
                    "x_velocity": x_velocity, "reward_forward": forward_reward, "reward_ctrl": -ctrl_cost,
                    "reward_survive": healthy_reward}
        truncated = False
        limit = self._limit
        if limit is not None:  # TimeLimit's own counter, so that the wrapper stays in step
            limit._elapsed_steps += 1
            if limit._elapsed_steps >= limit._max_episode_steps:
                truncated = True
        return observation, reward, terminated, truncated, info

    def _is_healthy(self, task: Any, qpos: np.ndarray, qvel: np.ndarray):
        """The task's ``is_healthy``, with its types (a Python bool for Hopper, numpy's for Walker2d)."""
        z, angle = qpos[1:3]
        min_z, max_z = task._healthy_z_range
        min_angle, max_angle = task._healthy_angle_range
        healthy_z = min_z < z < max_z
        healthy_angle = min_angle < angle < max_angle
        if self._kind == "walker":
            return healthy_z and healthy_angle
        min_state, max_state = task._healthy_state_range
        state = np.concatenate((qpos, qvel))[2:]
        healthy_state = np.all(np.logical_and(min_state < state, state < max_state))
        return all((healthy_state, healthy_z, healthy_angle))


def fast_task(env: gym.Env) -> gym.Env:
    """``env`` wrapped in :class:`FastTaskStep` where its fast path applies, else ``env`` itself.

    :param env: one task as ``gymnasium.make`` builds it (or any ``gym.Env``).
    """
    wrapped = FastTaskStep(env)
    return wrapped if wrapped.fast else env
