"""One task's fast step returns what the task returns through gymnasium.make's wrappers, bit for
bit and type for type, and steps the usual way wherever it cannot be sure of that."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import ipd_zoo
from ipd_zoo.envs.fast_task import FastTaskStep, fast_task
from helpers import LOCOMOTION_CASES, assert_same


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


@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["float32", "float64"])
@pytest.mark.parametrize("task, kwargs, scale", LOCOMOTION_CASES)
def test_the_fast_task_step_is_the_tasks_bit_for_bit(task, kwargs, scale, dtype):
    # float64 actions give the task a float64 control cost, float32 ones a float32 cost: both compared
    seed = len(kwargs) + int(10 * scale)
    assert run_both(task, 1000, seed=seed, scale=scale, dtype=dtype, **kwargs) > 0  # episode ends were compared too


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
