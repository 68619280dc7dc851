"""Library-free interop guarantees: what any MARL library's loop may do, and what it gets.

* A generic loop that samples an action for every agent (as RLlib, TorchRL and Tianshou do)
  plays exactly the episode of a loop that sends the learner's action only.
* The AEC env stepped with ``None`` for the peers plays the ParallelEnv's episode, with the
  same learner return.
* Reset infos carry the step infos' keys (TorchRL builds its specs from the reset).
* The deterministic action reaches the env through Gymnasium wrappers.
* The checker the examples report with can fail.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ipd_zoo
from interop_common import load_example

TASK = "Hopper-v5"
#: settings under which the three endings all happen within a few hundred steps
ENV_KW = dict(constraint=ipd_zoo.ConstraintSpec(threshold=0.3, start_step=5), max_cycles=25)

check = load_example("interop_check")


def learner_mu(obs: np.ndarray) -> np.ndarray:
    """A fixed deterministic policy of the state (stands in for a library's module)."""
    return 0.05 * np.tanh(obs[:3])


@pytest.fixture(scope="module")
def peers():
    return [check.torch_peer(11, 3, seed=j) for j in range(2)]


def _play_parallel(env, episodes: int, seed: int, sample_peers: bool):
    """Every step's (s_t, learner reward, learner flags, all infos) over ``episodes`` episodes."""
    rng = np.random.default_rng(seed)
    trace = []
    env.reset(seed=seed)
    for _ in range(episodes):
        obs, _ = env.reset()
        while env.agents:
            actions = {"learner": np.clip(rng.normal(0.0, 0.5, 3), -1.0, 1.0)}
            if sample_peers:  # what a library that acts for every agent sends
                actions.update({a: env.action_space(a).sample() for a in env.agents if a != "learner"})
            state = obs["learner"]
            obs, rewards, terms, truncs, infos = env.step(actions)
            trace.append((state, rewards["learner"], terms["learner"], truncs["learner"], infos))
    return trace


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return bool(np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True))


def test_sampling_every_agent_plays_the_learner_only_episode(peers):
    sampled = ipd_zoo.parallel_env(TASK, peers, learner_policy=learner_mu, **ENV_KW)
    sampled.action_space("peer_0").seed(123)
    learner_only = ipd_zoo.parallel_env(TASK, peers, learner_policy=learner_mu, **ENV_KW)
    a = _play_parallel(sampled, episodes=30, seed=7, sample_peers=True)
    b = _play_parallel(learner_only, episodes=30, seed=7, sample_peers=False)
    assert len(a) == len(b)
    for step_a, step_b in zip(a, b):
        assert _same(step_a, step_b)
    ends = [info["learner"] for (_, _, term, trunc, info) in a if term or trunc]
    # the comparison covered every kind of ending
    assert any(i["constraint_terminated"] for i in ends)
    assert any(i["task_terminated"] for i in ends)
    assert any(not i["constraint_terminated"] and not i["task_terminated"] for i in ends)


def test_aec_with_none_for_peers_plays_the_parallel_episode(peers):
    parallel = ipd_zoo.parallel_env(TASK, peers, learner_policy=learner_mu, **ENV_KW)
    aec = ipd_zoo.env(TASK, peers, learner_policy=learner_mu, **ENV_KW)
    episodes, seed = 10, 3
    trace = _play_parallel(parallel, episodes, seed, sample_peers=False)
    parallel_returns, ret = [], 0.0
    for _, reward, term, trunc, _ in trace:
        ret += reward
        if term or trunc:
            parallel_returns.append(ret)
            ret = 0.0

    rng = np.random.default_rng(seed)
    aec.reset(seed=seed)
    aec_returns, learner_obs = [], []
    for _ in range(episodes):
        aec.reset()
        ret = 0.0
        for agent in aec.agent_iter():
            obs, reward, term, trunc, info = aec.last()
            if agent == "learner":
                ret += reward
            if term or trunc:
                action = None
            elif agent == "learner":
                learner_obs.append(obs)
                action = np.clip(rng.normal(0.0, 0.5, 3), -1.0, 1.0)
            else:
                action = None  # held peers: the env computes their actions itself
            aec.step(action)
        aec_returns.append(ret)
    np.testing.assert_allclose(aec_returns, parallel_returns, rtol=0, atol=1e-12)
    # the learner saw the same states, turn by turn
    assert len(learner_obs) == len(trace)
    for seen, (state, *_) in zip(learner_obs, trace):
        np.testing.assert_array_equal(seen, state)


def test_reset_infos_carry_the_step_info_keys(peers):
    for view in (True, False):
        env = ipd_zoo.parallel_env(TASK, peers, peers_as_agents=view, learner_policy=learner_mu, **ENV_KW)
        _, reset_infos = env.reset(seed=0)
        _, _, _, _, step_infos = env.step({"learner": np.zeros(3)})
        for agent in env.possible_agents:
            assert set(reset_infos[agent]) == set(step_infos[agent]), (view, agent)
        if not view:
            assert set(reset_infos["learner"]["peers"]) == set(step_infos["learner"]["peers"])


def test_deterministic_action_through_gymnasium_wrappers(peers):
    env = gym.make(f"ipd_zoo/{TASK}", peers=peers, learner_policy=learner_mu, **ENV_KW)
    env = gym.wrappers.RecordEpisodeStatistics(gym.wrappers.ClipAction(env))
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        mu = learner_mu(obs)
        obs, _, term, trunc, info = env.step(rng.normal(0.0, 2.0, 3))  # clipped by the wrapper
        peer_info = info["peers"]
        expected = np.linalg.norm(peer_info["action"] - mu, axis=1)
        np.testing.assert_allclose(peer_info["distance"], expected, rtol=0, atol=1e-12)
        if term or trunc:
            obs, _ = env.reset()


def test_checker_catches_a_wrong_distance_and_a_lost_termination(peers):
    recorder = check.MuRecorder(learner_mu)
    obs = np.linspace(-0.5, 0.5, 11)
    mu = recorder(obs)
    own = check.peer_actions(peers, obs[None])[0]
    good = dict(
        peer_distance=np.linalg.norm(own - mu, axis=1),
        peer_action=own,
        terminated=True,
        truncated=False,
        constraint_terminated=True,
        task_terminated=False,
    )
    report = check.summarize("ok", recorder, [check.StepRecord(**good)], peers)
    assert report.max_distance_error < 1e-12 and report.bad_terminations == 0
    wrong = dict(good, peer_distance=good["peer_distance"] + 0.1, terminated=False, truncated=True)
    report = check.summarize("bad", recorder, [check.StepRecord(**wrong)], peers, max_cycles=25)
    assert report.max_distance_error == pytest.approx(0.1)
    assert report.bad_terminations == 1 and report.bad_truncations == 1
    with pytest.raises(ValueError, match="called 1 times"):
        check.summarize("short", recorder, [], peers)
