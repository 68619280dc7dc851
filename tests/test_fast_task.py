"""One task's fast step returns what the task returns through gymnasium.make's wrappers, bit for
bit and type for type, and steps the usual way wherever it cannot be sure of that."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import ipd_zoo
from ipd_zoo.envs.fast_task import FastTaskStep, fast_task
from helpers import assert_same


def run_both(task: str, steps: int, seed: int, scale: float, dtype=np.float32, **kwargs) -> int:
    """Step the task and its fast copy on the same random actions; return the episode ends seen."""
    plain = gym.make(task, **kwargs)
    fast = fast_task(gym.make(task, **kwargs))
    assert isinstance(fast, FastTaskStep) and fast.fast
    assert_same(plain.reset(seed=seed), fast.reset(seed=seed), "reset")
    rng = np.random.default_rng(seed)
    act_dim = plain.action_space.shape[0]
    ends = 0
    for t in range(steps):
        action = (rng.uniform(-1, 1, act_dim) * scale).astype(dtype)
        a, b = plain.step(action), fast.step(action)
        assert_same(a, b, f"step {t}")
        if a[2] or a[3]:
            ends += 1
            reseed = None if ends % 2 else seed + ends  # the task's own stream, and a new seed
            assert_same(plain.reset(seed=reseed), fast.reset(seed=reseed), f"reset after step {t}")
    plain.close()
    fast.close()
    return ends


@pytest.mark.parametrize(
    "task, kwargs, scale",
    [
        ("Hopper-v5", {}, 1.0),
        ("Hopper-v5", {}, 0.2),  # longer episodes: truncations at the time limit
        ("Walker2d-v5", {}, 1.0),
        ("HalfCheetah-v5", {"max_episode_steps": 300}, 1.0),
        ("Hopper-v5", {"terminate_when_unhealthy": False, "healthy_reward": 2.0, "ctrl_cost_weight": 0.01,
                       "exclude_current_positions_from_observation": False, "frame_skip": 3,
                       "max_episode_steps": 200}, 1.0),
        ("Walker2d-v5", {"max_episode_steps": 50, "reset_noise_scale": 0.1, "forward_reward_weight": 2.0,
                         "terminate_when_unhealthy": False}, 1.0),
        ("HalfCheetah-v5", {"exclude_current_positions_from_observation": False, "max_episode_steps": 100}, 1.5),
    ],
)
def test_the_fast_task_step_is_the_tasks_bit_for_bit(task, kwargs, scale):
    ends = run_both(task, 1500, seed=len(kwargs) + int(10 * scale), scale=scale, **kwargs)
    assert ends > 0  # terminations, truncations and the resets after them were compared too


@pytest.mark.parametrize("task", ["Hopper-v5", "Walker2d-v5", "HalfCheetah-v5"])
def test_float64_actions_give_the_tasks_float64_cost(task):
    assert run_both(task, 400, seed=7, scale=1.0, dtype=np.float64, max_episode_steps=150) > 0


class _Extra(gym.Wrapper):
    pass


@pytest.mark.parametrize(
    "make, why",
    [
        (lambda: gym.make("InvertedPendulum-v5"), "not a locomotion task it knows"),
        (lambda: _Extra(gym.make("Hopper-v5")), "a wrapper it does not know"),
        (lambda: gym.make("Hopper-v5", render_mode="human"), "the task draws a window at every step"),
    ],
)
def test_it_leaves_the_task_as_it_is_where_it_cannot_be_sure(make, why):
    env = make()
    assert fast_task(env) is env, why
    assert not FastTaskStep(env).fast
    env.close()


def test_an_unverified_gymnasium_release_steps_the_usual_way(monkeypatch):
    monkeypatch.setattr(gym, "__version__", "9.0.0")
    env = gym.make("Hopper-v5")
    assert fast_task(env) is env


def test_passive_checks_reset_order_and_wrong_shapes_stay_gymnasiums():
    fast = fast_task(gym.make("Hopper-v5"))
    with pytest.raises(gym.error.ResetNeeded):
        fast.step(np.zeros(3, dtype=np.float32))
    fast.reset(seed=0)
    checker = fast.env.env.env  # TimeLimit > OrderEnforcing > PassiveEnvChecker
    assert isinstance(checker, gym.wrappers.PassiveEnvChecker) and not checker.checked_step
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fast.step(np.zeros(3, dtype=np.float32))  # the first two steps pass through the checker
        fast.step(np.zeros(3, dtype=np.float32))
    assert checker.checked_step and checker.checked_data_reuse
    plain = gym.make("Hopper-v5")
    plain.reset(seed=0)
    for bad in (np.zeros(4, dtype=np.float32), np.zeros((1, 3), dtype=np.float32)):
        with pytest.raises(Exception) as expected:
            plain.step(bad)
        with pytest.raises(type(expected.value)):
            fast.step(bad)


def test_the_views_take_it_and_keep_their_numbers():
    # The ParallelEnv steps its task through the fast path, and a view built on a factory that
    # adds a wrapper of its own (so the usual step) returns the same episode bit for bit.
    fast = ipd_zoo.parallel_env("Hopper-v5")
    usual = ipd_zoo.parallel_env(lambda: _Extra(gym.make("Hopper-v5")))
    assert isinstance(fast.task, FastTaskStep) and not isinstance(usual.task, FastTaskStep)
    assert_same(fast.reset(seed=5), usual.reset(seed=5), "reset")
    rng = np.random.default_rng(5)
    for t in range(400):
        if not fast.agents:
            assert_same(fast.reset(), usual.reset(), f"reset at {t}")
        action = {"learner": rng.uniform(-1, 1, 3).astype(np.float32)}
        assert_same(fast.step(dict(action)), usual.step(dict(action)), f"step {t}")
