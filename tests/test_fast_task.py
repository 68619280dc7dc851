"""One task's fast step returns what the task returns through gymnasium.make's wrappers, bit for
bit and type for type, and steps the usual way wherever it cannot be sure of that."""

from __future__ import annotations

import copy
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import ipd_zoo
from ipd_zoo.envs.fast_task import FastTaskStep, fast_task
from helpers import LOCOMOTION_CASES, assert_same


def run_both(task: str, steps: int, seed: int, scale: float, dtype=np.float32, as_list: bool = False,
             **kwargs) -> int:
    """Step the task and its fast copy on the same random actions; return the episode ends seen.

    Checks too that the fast copy's task stepped the usual way only for PassiveEnvChecker's first two
    steps (so that the comparison is of the fast path)."""
    plain = gym.make(task, **kwargs)
    fast = fast_task(gym.make(task, **kwargs))
    assert isinstance(fast, FastTaskStep) and fast.fast
    usual = _count_usual_steps(fast)
    assert_same(plain.reset(seed=seed), fast.reset(seed=seed), "reset")
    rng = np.random.default_rng(seed)
    act_dim = plain.action_space.shape[0]
    ends = 0
    for t in range(steps):
        action = (rng.uniform(-1, 1, act_dim) * scale).astype(dtype)
        if as_list:
            action = action.tolist()
        a, b = plain.step(action), fast.step(action)
        assert_same(a, b, f"step {t}")
        if a[2] or a[3]:
            ends += 1
            reseed = None if ends % 2 else seed + ends  # the task's own stream, and a new seed
            assert_same(plain.reset(seed=reseed), fast.reset(seed=reseed), f"reset after step {t}")
    checked = 2 if kwargs.get("disable_env_checker") is not True else 0
    assert len(usual) == min(checked, steps), f"the task's own step ran {len(usual)} times"
    plain.close()
    fast.close()
    return ends


def _count_usual_steps(env: gym.Env) -> list:
    """A list that grows by one whenever ``env``'s task is stepped by its own ``step``."""
    calls, task = [], env.unwrapped
    own = task.step

    def counted(action):
        calls.append(1)
        return own(action)

    task.step = counted
    return calls


@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=["float32", "float64"])
@pytest.mark.parametrize("task, kwargs, scale", LOCOMOTION_CASES)
def test_the_fast_task_step_is_the_tasks_bit_for_bit(task, kwargs, scale, dtype):
    # float64 actions give the task a float64 control cost, float32 ones a float32 cost: both compared
    seed = len(kwargs) + int(10 * scale)
    assert run_both(task, 1000, seed=seed, scale=scale, dtype=dtype, **kwargs) > 0  # episode ends were compared too


@pytest.mark.parametrize("kwargs", [
    {"max_episode_steps": -1},  # no TimeLimit
    {"disable_env_checker": True, "max_episode_steps": 200},  # no PassiveEnvChecker: fast from the first step
    {"render_mode": "rgb_array", "max_episode_steps": 200},  # drawn on request only: the step is the same
], ids=["no-time-limit", "no-env-checker", "rgb-array"])
def test_the_wrappers_gymnasium_make_may_leave_out_or_add(kwargs):
    assert run_both("Hopper-v5", 300, seed=11, scale=1.0, **kwargs) > 0


def test_actions_as_lists_step_the_same():
    assert run_both("Walker2d-v5", 300, seed=12, scale=1.0, as_list=True, max_episode_steps=100) > 0


def _episode(env: gym.Env, seed: int, steps: int = 200) -> list:
    out = [env.reset(seed=seed)]
    width = env.action_space.shape
    for t in range(steps):
        out.append(env.step(np.full(width, 0.4 * np.sin(t / 7), dtype=np.float32)))
        if out[-1][2] or out[-1][3]:
            out.append(env.reset())
    return out


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_env_steps_its_own_physics(how):
    original = fast_task(gym.make("Hopper-v5"))
    original.reset(seed=1)
    copied = copy.deepcopy(original) if how == "deepcopy" else pickle.loads(pickle.dumps(original))
    assert isinstance(copied, FastTaskStep) and copied._task is copied.unwrapped
    assert_same(_episode(gym.make("Hopper-v5"), 3), _episode(copied, 3), how)


def test_settings_changed_after_construction_are_the_tasks():
    plain, fast = gym.make("HalfCheetah-v5"), fast_task(gym.make("HalfCheetah-v5"))
    for env in (plain, fast):
        env.unwrapped._ctrl_cost_weight = 0.5
        env.unwrapped.frame_skip = 2
    assert_same(_episode(plain, 4), _episode(fast, 4), "changed settings")


def test_the_spec_rebuilds_the_fast_env():
    fast = fast_task(gym.make("Hopper-v5", ctrl_cost_weight=0.01))
    rebuilt = gym.make(fast.spec)
    assert isinstance(rebuilt, FastTaskStep) and rebuilt.unwrapped._ctrl_cost_weight == 0.01
    assert_same(_episode(fast, 5), _episode(rebuilt, 5), "rebuilt")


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
