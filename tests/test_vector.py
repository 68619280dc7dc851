"""The batched path: SocialInfluenceVectorEnv against K separate ParallelEnvs, autoreset, enforce=False."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from ipd_zoo import LEARNER, ConstraintSpec, SocialInfluenceVectorEnv, make_vector_task, parallel_env


def test_vector_matches_parallel_envs_on_hopper(peers_for):
    """K = 2 copies vs 2 ParallelEnvs, same seeds and actions, over several episodes each.

    Copy 0 plays close to peer_0 (the constraint ends its episodes), copy 1 plays at random (the
    task ends its episodes). Every decision, the autoreset observation and final_obs must agree."""
    peers = peers_for("Hopper-v5", 3, seed=2)
    kwargs = dict(constraint=ConstraintSpec(threshold=0.5, start_step=10))
    vec = SocialInfluenceVectorEnv(make_vector_task("Hopper-v5", 2), peers, **kwargs)
    pars = [parallel_env("Hopper-v5", peers, **kwargs) for _ in range(2)]
    seeds = [5, 6]
    obs_v, _ = vec.reset(seed=seeds)
    obs_p = [par.reset(seed=s)[0][LEARNER] for par, s in zip(pars, seeds)]
    np.testing.assert_array_equal(obs_v, np.stack(obs_p))
    rng = np.random.default_rng(0)
    endings = {0: [], 1: []}
    for step in range(150):
        mu = np.stack([
            np.clip(peers[0](obs_p[0][None])[0] + rng.normal(scale=0.05, size=3), -1, 1),
            rng.uniform(-1, 1, size=3),
        ])
        actions = np.clip(mu + rng.normal(scale=0.1, size=mu.shape), -1, 1).astype(np.float32)
        obs_v, rew_v, term_v, trunc_v, info_v = vec.step(actions, mu)
        for k, par in enumerate(pars):
            obs, rew, term, trunc, info = par.step({LEARNER: actions[k]}, deterministic_action=mu[k])
            learner = info[LEARNER]
            assert rew_v[k] == rew[LEARNER]
            assert (term_v[k], trunc_v[k]) == (term[LEARNER], trunc[LEARNER])
            # floats agree to rounding (the peers see a (K, obs) batch instead of (1, obs))
            assert info_v["uniqueness"][k] == pytest.approx(learner["uniqueness"], rel=1e-9)
            assert info_v["constraint_terminated"][k] == learner["constraint_terminated"]
            assert info_v["constraint_violated"][k] == learner["constraint_terminated"]
            assert info_v["task_terminated"][k] == learner["task_terminated"]
            for j in range(3):
                assert info_v["peer_distance"][k, j] == pytest.approx(info[f"peer_{j}"]["distance"], rel=1e-9)
                assert info_v["peer_uniqueness"][k, j] == pytest.approx(info[f"peer_{j}"]["uniqueness"], rel=1e-9)
                assert info_v["peer_vote"][k, j] == info[f"peer_{j}"]["vote"]
            if par.agents:
                np.testing.assert_array_equal(obs_v[k], obs[LEARNER])
                assert not (info_v.get("_final_obs") is not None and info_v["_final_obs"][k])
                obs_p[k] = obs[LEARNER]
            else:
                # the episode ended: final_obs holds its last observation, the returned one starts
                # the next episode (the task's RNG continues, as an unseeded reset does)
                assert info_v["_final_obs"][k]
                np.testing.assert_array_equal(info_v["final_obs"][k], obs[LEARNER])
                endings[k].append("constraint" if learner["constraint_terminated"] else "task")
                obs_p[k] = par.reset()[0][LEARNER]
                np.testing.assert_array_equal(obs_v[k], obs_p[k])
    # both kinds of ending happened, several times
    assert endings[0].count("constraint") >= 2, endings
    assert endings[1].count("task") >= 2, endings
    vec.close()


def test_constraint_ended_episode_is_reset(tiny, const_peer):
    """TinyTask (s_t = [t, z]): copy 0 copies the peer (d = 0) and is ended by the cumulative
    rule at t = tS = 2 (S_2 = -0.5 <= -0.1); copy 1 stays 5 away."""
    vec = SocialInfluenceVectorEnv(make_vector_task(tiny(), 2), [const_peer([0.0, 0.0])],
                                   constraint=ConstraintSpec(threshold=0.5, start_step=2))
    obs, _ = vec.reset(seed=[0, 1])
    z0 = obs[0, 1]
    actions = np.array([[0.0, 0.0], [5.0, 0.0]])
    for t in range(2):
        obs, rewards, term, trunc, info = vec.step(actions)
        assert not term.any() and not info.get("_final_obs", np.zeros(2, dtype=bool)).any()
    obs, rewards, term, trunc, info = vec.step(actions)
    assert term.tolist() == [True, False] and trunc.tolist() == [False, False]
    assert info["constraint_terminated"].tolist() == [True, False]
    assert info["task_terminated"].tolist() == [False, False]
    assert info["_final_obs"].tolist() == [True, False]
    np.testing.assert_array_equal(info["final_obs"][0], [3.0, z0])  # the episode's last obs
    assert obs[0, 0] == 0.0 and obs[0, 1] != z0  # a fresh episode: t = 0, a new z
    assert obs[1, 0] == 3.0  # the other copy carries on
    assert rewards.tolist() == [0.5, 5.5]
    # the constraint's statistics restarted for copy 0 only
    obs, rewards, term, trunc, info = vec.step(np.array([[4.0, 0.0], [5.0, 0.0]]))
    assert info["peer_uniqueness"].tolist() == [[4.0], [5.0]]
    assert obs[0, 0] == 1.0 and obs[1, 0] == 4.0


def test_enforce_false_never_terminates_but_reports(tiny, const_peer):
    kwargs = dict(threshold=0.5, start_step=2)
    vec = SocialInfluenceVectorEnv(make_vector_task(tiny(), 2), [const_peer([0.0, 0.0])], constraint=ConstraintSpec(enforce=False, **kwargs))
    vec.reset(seed=0)
    actions = np.array([[0.0, 0.0], [5.0, 0.0]])
    violated = []
    for t in range(30):
        obs, rewards, term, trunc, info = vec.step(actions)
        assert not term.any() and not trunc.any()
        assert not info["constraint_terminated"].any()
        assert info["uniqueness"].tolist() == [0.0, 5.0]
        assert obs[:, 0].tolist() == [t + 1.0, t + 1.0]  # nobody was reset
        violated.append(info["constraint_violated"].tolist())
    # S_t = -0.5 (t - 1) for copy 0 from t = 2: violated from t = 2 on, copy 1 never
    assert violated == [[False, False]] * 2 + [[True, False]] * 28
    assert info["peer_vote"].tolist() == [[True], [False]]


def test_vector_with_no_peers_is_the_plain_vector_task(tiny):
    vec = SocialInfluenceVectorEnv(make_vector_task(tiny(), 3), [], threshold=0.5)
    plain = make_vector_task(tiny(), 3)
    obs_v, _ = vec.reset(seed=3)
    obs_p, _ = plain.reset(seed=3)
    np.testing.assert_array_equal(obs_v, obs_p)
    for t in range(5):
        a = np.full((3, 2), float(t))
        obs_v, r_v, te_v, tr_v, info = vec.step(a)
        obs_p, r_p, te_p, tr_p, _ = plain.step(a)
        np.testing.assert_array_equal(obs_v, obs_p)
        np.testing.assert_array_equal(r_v, r_p)
        assert not te_v.any() and np.isinf(info["uniqueness"]).all()
        assert info["peer_distance"].shape == (3, 0)


def test_vector_bad_input(tiny, const_peer, make_mlp):
    vec = SocialInfluenceVectorEnv(make_vector_task(tiny(), 2), [const_peer([0.0, 0.0])], threshold=0.5)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 2)))
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions has shape \(3, 2\), expected \(2, 2\)"):
        vec.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="deterministic_actions has shape"):
        vec.step(np.zeros((2, 2)), np.zeros(2))
    with pytest.raises(ValueError, match="actions contains NaN"):
        vec.step(np.array([[0.0, np.nan], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="deterministic_actions contains NaN or infinite"):
        vec.step(np.zeros((2, 2)), np.array([[0.0, np.inf], [0.0, 0.0]]))
    assert vec.envs.envs[0].unwrapped.num_steps == 0
    next_step = gym.vector.SyncVectorEnv([tiny()] * 2, autoreset_mode=AutoresetMode.NEXT_STEP)
    with pytest.raises(ValueError, match="SAME_STEP"):
        SocialInfluenceVectorEnv(next_step, [], threshold=0.5)
    with pytest.raises(ValueError, match="expects observations of size 5"):
        SocialInfluenceVectorEnv(make_vector_task(tiny(), 2), [make_mlp(0, 5, 2)], threshold=0.5)
    with pytest.raises(ValueError, match="num_envs must be >= 1"):
        make_vector_task(tiny(), 0)
    with pytest.raises(ValueError, match="unknown vectorization"):
        make_vector_task(tiny(), 2, vectorization="threads")
