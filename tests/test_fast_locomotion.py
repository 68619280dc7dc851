"""The fast locomotion step returns what Gymnasium's SyncVectorEnv returns, bit for bit, and
steps the usual way wherever it cannot be sure of that."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from ipd_zoo.envs.fast_locomotion import DropStepInfo, FastSyncVectorEnv, fast_step_plan
from ipd_zoo.envs.split_vector import SplitVectorEnv
from ipd_zoo.envs.vector import make_vector_task

from helpers import LOCOMOTION_CASES, assert_same


def run_both(task: str, steps: int, seed: int, scale: float, num_envs: int = 8, threads: int = 1, **kwargs):
    """Step a plain and a fast vector env on the same random actions; return the episode ends seen."""
    plain = make_vector_task(task, num_envs, keep_task_info=False, fast_step=False, **kwargs)
    fast = make_vector_task(task, num_envs, keep_task_info=False, physics_threads=threads, **kwargs)
    assert isinstance(fast, FastSyncVectorEnv) and fast.fast
    assert fast.physics_threads == min(threads, num_envs)
    assert_same(plain.reset(seed=seed), fast.reset(seed=seed), "reset")
    rng = np.random.default_rng(seed)
    act_dim = plain.single_action_space.shape[0]
    ends = 0
    for t in range(steps):
        actions = (rng.uniform(-1, 1, (num_envs, act_dim)) * scale).astype(np.float32)
        a, b = plain.step(actions), fast.step(actions)
        assert_same(a, b, f"step {t}")
        ends += int(np.count_nonzero(a[2] | a[3]))
        if t == steps // 2:  # a masked reset, as the constraint's restarts do
            mask = rng.random(num_envs) < 0.5
            assert_same(plain.reset(options={"reset_mask": mask}), fast.reset(options={"reset_mask": mask}), "masked")
        if t == 3 * steps // 4:
            assert_same(plain.reset(seed=seed + 1), fast.reset(seed=seed + 1), "reseeded")
    plain.close()
    fast.close()
    return ends


@pytest.mark.parametrize("task, kwargs, scale", LOCOMOTION_CASES)
def test_the_fast_step_is_gymnasiums_bit_for_bit(task, kwargs, scale):
    ends = run_both(task, 1200, seed=len(kwargs) + int(10 * scale), scale=scale, **kwargs)
    assert ends > 0  # terminations, truncations and their autoresets were compared too


@pytest.mark.parametrize("task, threads, num_envs, kwargs", [
    ("Hopper-v5", 2, 8, {}), ("Walker2d-v5", 3, 8, {}), ("HalfCheetah-v5", 2, 5, {"max_episode_steps": 200}),
    ("Hopper-v5", 4, 2, {})])
def test_physics_threads_change_no_number(task, threads, num_envs, kwargs):
    # Each copy's physics is the same whichever thread steps it: uneven shares and more threads
    # than copies too.
    assert run_both(task, 600, seed=threads, scale=1.0, num_envs=num_envs, threads=threads, **kwargs) > 0


def test_physics_threads_are_checked_and_end_with_the_env():
    with pytest.raises(ValueError, match="physics_threads"):
        make_vector_task("Hopper-v5", 2, keep_task_info=False, physics_threads=0)
    env = make_vector_task("Hopper-v5", 4, keep_task_info=False, physics_threads=2)
    pool = env._pool
    env.reset(seed=0)
    env.step(np.zeros((4, 3), dtype=np.float32))
    env.close()
    assert env._pool is None and pool._shutdown
    slow = make_vector_task("Hopper-v5", 2, keep_task_info=True, physics_threads=2)  # no fast path: no threads
    assert slow.physics_threads == 1 and slow._pool is None


def test_float64_actions_and_one_copy():
    plain = make_vector_task("Hopper-v5", 1, keep_task_info=False, fast_step=False)
    fast = make_vector_task("Hopper-v5", 1, keep_task_info=False)
    assert_same(plain.reset(seed=3), fast.reset(seed=3), "reset")
    rng = np.random.default_rng(3)
    for t in range(300):
        actions = rng.uniform(-1, 1, (1, 3))  # float64: the control cost is float64 too
        assert_same(plain.step(actions), fast.step(actions), f"step {t}")


def test_the_split_vector_env_takes_it_in_every_share():
    fns = [lambda: DropStepInfo(gym.make("Hopper-v5"))] * 4
    split = SplitVectorEnv(fns, workers=2, context="fork")
    plain = make_vector_task("Hopper-v5", 4, keep_task_info=False, fast_step=False)
    try:
        assert split.local.fast
        assert_same(plain.reset(seed=0), split.reset(seed=0), "reset")
        rng = np.random.default_rng(0)
        for t in range(200):
            actions = rng.uniform(-1, 1, (4, 3)).astype(np.float32)
            a, b = plain.step(actions), split.step(actions)
            for x, y, name in zip(a[:4], b[:4], ("obs", "rewards", "terminated", "truncated")):
                assert_same(x, y, f"step {t} {name}")
    finally:
        split.close()


class _Extra(gym.Wrapper):
    pass


@pytest.mark.parametrize(
    "make, why",
    [
        (lambda: make_vector_task("Hopper-v5", 2), "the task's step info is kept"),
        (lambda: make_vector_task("InvertedPendulum-v5", 2, keep_task_info=False), "not a locomotion task it knows"),
        (lambda: FastSyncVectorEnv([lambda: DropStepInfo(_Extra(gym.make("Hopper-v5")))] * 2, DropStepInfo),
         "a wrapper it does not know"),
        (lambda: FastSyncVectorEnv([lambda: DropStepInfo(gym.make("Hopper-v5", render_mode="rgb_array"))] * 2,
                                   DropStepInfo), "a render mode"),
    ],
)
def test_it_steps_the_usual_way_where_it_cannot_be_sure(make, why):
    envs = make()
    assert not getattr(envs, "fast", False), why
    envs.reset(seed=0)
    envs.step(np.zeros(envs.action_space.shape, dtype=np.float32))  # and still works
    envs.close()


def test_the_plan_reads_the_tasks_settings():
    plan = fast_step_plan(DropStepInfo(gym.make("Hopper-v5", healthy_z_range=(0.5, 3.0), ctrl_cost_weight=0.02)),
                          DropStepInfo)
    assert plan.healthy_z == (0.5, 3.0) and plan.ctrl_cost_weight == 0.02 and plan.clip_qvel == 10.0
    assert fast_step_plan(DropStepInfo(gym.make("HalfCheetah-v5")), DropStepInfo).healthy_z is None
    assert fast_step_plan(gym.make("Hopper-v5"), DropStepInfo) is None  # info kept


def test_an_unverified_gymnasium_release_steps_the_usual_way(monkeypatch):
    monkeypatch.setattr(gym, "__version__", "9.0.0")
    assert fast_step_plan(DropStepInfo(gym.make("Hopper-v5")), DropStepInfo) is None
    assert not make_vector_task("Hopper-v5", 2, keep_task_info=False).fast


def test_step_before_reset_and_wrong_shapes_are_refused_as_gymnasium_does():
    fast = make_vector_task("Hopper-v5", 2, keep_task_info=False)
    with pytest.raises(gym.error.ResetNeeded):
        fast.step(np.zeros((2, 3), dtype=np.float32))
    fast.reset(seed=0)
    plain = make_vector_task("Hopper-v5", 2, keep_task_info=False, fast_step=False)
    plain.reset(seed=0)
    bad = np.zeros((2, 4), dtype=np.float32)
    with pytest.raises(Exception) as expected:
        plain.step(bad)
    with pytest.raises(type(expected.value)):
        fast.step(bad)
