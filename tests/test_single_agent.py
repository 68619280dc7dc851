"""The single-agent Gymnasium view of the learner (LearnerEnv / learner_env)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from ipd_zoo import LEARNER, ConstraintSpec, ExternalPeer, LearnerEnv, learner_env, parallel_env

LEARNER_KEYS = {"uniqueness", "constraint_terminated", "constraint_violated", "task_terminated"}
PEER_KEYS = {"distance", "uniqueness", "vote", "action"}


@pytest.mark.parametrize("num_peers", [0, 2])
def test_check_env_passes(num_peers, peers_for):
    peers = peers_for("Hopper-v5", num_peers)
    env = learner_env("Hopper-v5", peers=peers, threshold=0.5 if num_peers else None, learner_policy="executed")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    # check_env reports its findings as warnings; the only expected ones are the same as for the
    # plain MuJoCo task (its observation space is unbounded)
    findings = [str(w.message) for w in caught if "settotalmass" not in str(w.message)]
    assert [f for f in findings if "infinity" not in f] == []
    assert isinstance(env, gym.Env) and env.observation_space.shape == (11,) and env.action_space.shape == (3,)

    obs, reset_info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert isinstance(reward, float) and isinstance(terminated, bool) and isinstance(truncated, bool)
    assert LEARNER_KEYS <= set(info) and set(reset_info) == set(info)  # one set of keys throughout
    assert set(info["peers"]) == PEER_KEYS
    for key in ("distance", "uniqueness", "vote"):
        assert info["peers"][key].shape == (num_peers,)
    assert info["peers"]["action"].shape == (num_peers, 3)
    assert "x_position" in info and "x_velocity" in info  # the task's own keys are kept
    if num_peers:
        assert info["uniqueness"] == pytest.approx(info["peers"]["uniqueness"].min())
    else:
        assert info["uniqueness"] == float("inf")
    env.close()


def test_learner_env_matches_the_parallel_env(peers_for):
    peers = peers_for("Hopper-v5", 2, seed=7)
    kwargs = dict(constraint=ConstraintSpec(threshold=1.2, start_step=5))
    single = learner_env("Hopper-v5", peers=peers, **kwargs)
    par = parallel_env("Hopper-v5", peers, **kwargs)
    rng = np.random.default_rng(0)
    obs_s, _ = single.reset(seed=4)
    obs_p, _ = par.reset(seed=4)
    assert np.array_equal(obs_s, obs_p[LEARNER])
    for t in range(200):
        action = rng.uniform(-1, 1, size=3).astype(np.float32)
        mu = np.clip(action + rng.normal(scale=0.1, size=3), -1, 1)
        single.set_deterministic_action(mu)
        obs_s, r_s, term_s, trunc_s, info_s = single.step(action)
        obs_p, r_p, term_p, trunc_p, info_p = par.step({LEARNER: action}, deterministic_action=mu)
        assert np.array_equal(obs_s, obs_p[LEARNER]) and r_s == r_p[LEARNER]
        assert (term_s, trunc_s) == (term_p[LEARNER], trunc_p[LEARNER])
        for key in LEARNER_KEYS:
            assert info_s[key] == info_p[LEARNER][key]
        for j in range(2):
            for key in ("distance", "uniqueness", "vote"):
                assert info_s["peers"][key][j] == info_p[f"peer_{j}"][key]
            assert np.array_equal(info_s["peers"]["action"][j], info_p[f"peer_{j}"]["action"])
        if term_s or trunc_s:
            break
    assert term_s  # Hopper with random actions falls, or the constraint ends it, well before 200


def test_deterministic_action_through_wrappers(tiny, const_peer):
    """``env.unwrapped.set_deterministic_action`` reaches the comparison through Gymnasium wrappers."""
    env = gym.wrappers.RecordEpisodeStatistics(learner_env(tiny(), peers=[const_peer([0.0, 0.0])], threshold=0.1))
    env.reset(seed=0)
    env.unwrapped.set_deterministic_action(np.array([0.375, 0.5]))
    _, reward, _, _, info = env.step(np.array([3.0, 4.0]))
    assert info["peers"]["distance"][0] == 0.625 and reward == 3.5
    env.unwrapped.set_learner_policy(lambda obs: np.array([0.0, obs[0]]))  # s_1 = [1, z]: mu = [0, 1]
    _, _, _, _, info = env.step(np.array([3.0, 4.0]))
    assert info["peers"]["distance"][0] == 1.0


def test_constraint_termination_in_the_single_agent_view(tiny, const_peer):
    env = learner_env(tiny(), peers=[const_peer([0.0, 0.0])], constraint=ConstraintSpec(threshold=0.5, rule="average", start_step=1))
    env.reset(seed=0)
    flags = []
    for _ in range(3):
        _, _, terminated, truncated, info = env.step(np.zeros(2))
        flags.append((terminated, truncated, info["constraint_terminated"], bool(info["peers"]["vote"][0])))
    assert flags == [(False, False, False, False), (False, False, False, False), (True, False, True, True)]


def test_learner_env_refuses_external_peers(tiny):
    with pytest.raises(ValueError, match="ExternalPeer"):
        learner_env(tiny(), peers=[ExternalPeer()], threshold=0.1)
    with pytest.raises(ValueError, match="learner-only view"):
        LearnerEnv(parallel_env(tiny(), [ExternalPeer()], threshold=0.1))
