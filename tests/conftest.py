"""Shared fixtures for the environment-side tests.

Fixtures (session-scoped factories, so hypothesis tests may use them too):

* ``tiny(act_dim=2, terminate_at=None, max_steps=None)``: a zero-argument factory of
  :class:`TinyTask`, a deterministic Gymnasium env whose observations are known in advance
  (``s_t = [t, z]``, ``z`` drawn once per episode from the seeded RNG), for hand-computed traces;
* ``make_mlp(seed, obs_dim, act_dim, ...)``: a random :class:`~ipd_zoo.peers.FrozenMLP`;
* ``peers_for(task_id, m)``: ``m`` random FrozenMLP peers sized for a MuJoCo task;
* ``const_peer(action)`` / ``obs_peer(scale)``: scripted peers as plain callables;
* ``task_dims``: observation and action sizes of the MuJoCo tasks the suite uses.
"""

from __future__ import annotations

import functools

from typing import Callable, Sequence

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit

from ipd_zoo.peers import FrozenMLP

#: (obs_dim, act_dim) of each task, as Gymnasium documents them
TASK_DIMS = {"Hopper-v5": (11, 3), "Walker2d-v5": (17, 6), "HalfCheetah-v5": (17, 6)}


class TinyTask(gym.Env):
    """A tiny deterministic task with a Box observation and a Box action.

    ``s_t = [t, z]`` where ``t`` counts the steps of the episode and ``z`` is drawn from the
    env's seeded RNG at reset (so seeding matters, but ``s_t[0]`` is known exactly).
    The reward is ``a[0] + 0.5`` for the executed action ``a``. It never terminates by itself
    unless ``terminate_at`` is given (then it terminates once ``t`` reaches that value).
    ``num_steps`` counts the calls to ``step`` since the last reset (the envs probe one step
    at construction to learn the task's info keys).
    """

    metadata = {"render_modes": [], "render_fps": 30}

    def __init__(self, act_dim: int = 2, terminate_at: int | None = None):
        self.observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float64)
        self.action_space = spaces.Box(-10.0, 10.0, (act_dim,), np.float64)
        self.terminate_at = terminate_at
        self.t = 0
        self.z = 0.0
        self.num_steps = 0

    def _obs(self) -> np.ndarray:
        return np.array([float(self.t), self.z])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.num_steps = 0
        self.z = float(self.np_random.uniform(-1.0, 1.0))
        return self._obs(), {"tiny_reset": True}

    def step(self, action):
        self.num_steps += 1
        self.t += 1
        reward = float(action[0]) + 0.5
        terminated = self.terminate_at is not None and self.t >= self.terminate_at
        return self._obs(), reward, terminated, False, {"tiny_t": self.t}


def _make_tiny(act_dim: int, terminate_at: int | None, max_steps: int | None) -> gym.Env:
    task = TinyTask(act_dim, terminate_at)
    return TimeLimit(task, max_episode_steps=max_steps) if max_steps else task


def _tiny_factory(act_dim: int = 2, terminate_at: int | None = None, max_steps: int | None = None) -> Callable[[], gym.Env]:
    """A zero-argument factory of :class:`TinyTask` (wrapped in ``TimeLimit`` if ``max_steps``);
    picklable, so the split vector env's workers can take it whatever the start method."""
    return functools.partial(_make_tiny, act_dim, terminate_at, max_steps)


def _const_peer(action: Sequence[float]) -> Callable[[np.ndarray], np.ndarray]:
    """A plain callable peer that always answers ``action``."""
    action = np.asarray(action, dtype=np.float64)

    def peer(obs: np.ndarray) -> np.ndarray:
        return np.tile(action, (np.asarray(obs).shape[0], 1))

    return peer


def _obs_peer(scale: float, act_dim: int = 2) -> Callable[[np.ndarray], np.ndarray]:
    """A plain callable peer answering ``[scale * obs[0], 0, ...]``: its action depends on ``s_t``."""

    def peer(obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        out = np.zeros((obs.shape[0], act_dim))
        out[:, 0] = scale * obs[:, 0]
        return out

    return peer


def _random_mlp(
    seed: int,
    obs_dim: int,
    act_dim: int,
    hidden: Sequence[int] = (8,),
    *,
    normalised: bool = True,
    obs_clip: float | None = 5.0,
    weight_scale: float = 0.5,
    action_scale: Sequence[float] | None = None,
) -> FrozenMLP:
    """A random tanh MLP ``obs -> hidden... -> act`` with its own observation normalisation."""
    rng = np.random.default_rng(seed)
    sizes = (obs_dim, *hidden, act_dim)
    weights = tuple(rng.normal(scale=weight_scale, size=(i, o)) for i, o in zip(sizes[:-1], sizes[1:]))
    biases = tuple(rng.normal(scale=0.1, size=o) for o in sizes[1:])
    return FrozenMLP(
        weights,
        biases,
        ("tanh",) * len(weights),
        obs_mean=rng.normal(size=obs_dim) if normalised else None,
        obs_std=rng.uniform(0.5, 2.0, size=obs_dim) if normalised else None,
        obs_clip=obs_clip if normalised else None,
        action_scale=None if action_scale is None else np.asarray(action_scale, dtype=np.float64),
    )


@pytest.fixture(scope="session")
def make_mlp():
    """``make_mlp(seed, obs_dim, act_dim, hidden=(8,), ...)`` -> a random :class:`FrozenMLP`."""
    return _random_mlp


@pytest.fixture(scope="session")
def tiny():
    """``tiny(act_dim=2, terminate_at=None, max_steps=None)`` -> zero-argument TinyTask factory."""
    return _tiny_factory


@pytest.fixture(scope="session")
def peers_for():
    """``peers_for(task_id, m)`` -> ``m`` distinct random FrozenMLP peers sized for the task."""

    def make(task_id: str, m: int, seed: int = 0) -> list[FrozenMLP]:
        obs_dim, act_dim = TASK_DIMS[task_id]
        return [_random_mlp(seed + 100 * j, obs_dim, act_dim, hidden=(16,)) for j in range(m)]

    return make


@pytest.fixture(scope="session")
def const_peer():
    """``const_peer(action)`` -> a plain callable peer that always answers ``action``."""
    return _const_peer


@pytest.fixture(scope="session")
def obs_peer():
    """``obs_peer(scale, act_dim=2)`` -> a plain callable peer answering ``[scale * obs[0], 0...]``."""
    return _obs_peer


@pytest.fixture(scope="session")
def task_dims():
    """``{task_id: (obs_dim, act_dim)}`` for the MuJoCo tasks of the suite."""
    return dict(TASK_DIMS)
