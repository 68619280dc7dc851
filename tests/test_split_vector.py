"""SplitVectorEnv: copies shared over processes behave exactly like one SyncVectorEnv."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from ipd_zoo import SocialInfluenceVectorEnv, make_vector_task
from ipd_zoo.envs.split_vector import SplitVectorEnv


def _roll(envs, actions):
    obs, _ = envs.reset(seed=3)
    trace = [obs]
    finals = []
    for a in actions:
        obs, reward, terminated, truncated, infos = envs.step(a)
        trace += [obs, reward, terminated, truncated]
        if "_final_obs" in infos:
            finals += [infos["_final_obs"].copy(), np.stack([x for x in infos["final_obs"][infos["_final_obs"]]])]
    return trace, finals


def test_split_matches_sync_over_episodes_with_autoreset():
    actions = np.random.default_rng(0).uniform(-1, 1, size=(120, 5, 3))
    sync = make_vector_task("Hopper-v5", 5, max_episode_steps=40)
    split = make_vector_task("Hopper-v5", 5, vectorization="split", workers=2, max_episode_steps=40)
    try:
        assert isinstance(split, SplitVectorEnv) and split.sizes == [2, 3]
        trace_a, finals_a = _roll(sync, actions)
        trace_b, finals_b = _roll(split, actions)
    finally:
        sync.close()
        split.close()
    assert finals_a, "the schedule must include finished episodes"
    assert len(trace_a) == len(trace_b)
    for x, y in zip(trace_a + finals_a, trace_b + finals_b):
        np.testing.assert_array_equal(x, y)


def test_partial_reset_mask_resets_only_those_copies():
    split = make_vector_task("HalfCheetah-v5", 4, vectorization="split", workers=2)
    try:
        first, _ = split.reset(seed=0)
        for _ in range(5):
            obs, *_ = split.step(np.zeros((4, 6)))
        mask = np.array([False, False, True, False])  # only the worker's share is touched
        again, _ = split.reset(seed=[None, None, 0 + 2, None], options={"reset_mask": mask})
        np.testing.assert_array_equal(again[2], first[2])  # same seed: same start
        np.testing.assert_array_equal(again[[0, 1, 3]], obs[[0, 1, 3]])  # others untouched
    finally:
        split.close()


def test_social_vector_env_on_split_copies_matches_sync(make_mlp):
    peers = [make_mlp(j, 11, 3, hidden=(16,)) for j in range(3)]
    actions = np.random.default_rng(1).uniform(-1, 1, size=(60, 4, 3))
    results = []
    for mode in ("sync", "split"):
        envs = SocialInfluenceVectorEnv(make_vector_task("Hopper-v5", 4, vectorization=mode), peers, threshold=3.0)
        try:
            envs.reset(seed=5)
            out = []
            for a in actions:
                obs, reward, terminated, truncated, infos = envs.step(a)
                out += [obs, terminated, infos["uniqueness"], infos["constraint_terminated"]]
            results.append(out)
        finally:
            envs.close()
    assert any(x.any() for x in results[0][3::4]), "the constraint must fire somewhere"
    for x, y in zip(*results):
        np.testing.assert_array_equal(x, y)


def _good_env():
    return gym.make("Hopper-v5")


def _broken_env():
    raise RuntimeError("cannot build this task")


def test_worker_failure_is_reported():
    # The first copy is built here, the second in the worker: its error must reach us.
    with pytest.raises(RuntimeError, match="worker failed(.|\n)*cannot build this task"):
        SplitVectorEnv([_good_env, _broken_env], workers=2)


def test_workers_must_fit_the_copies():
    with pytest.raises(ValueError, match="workers must be between 1 and the number of copies"):
        SplitVectorEnv([_good_env, _good_env], workers=3)
