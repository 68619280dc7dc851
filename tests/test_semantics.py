"""Semantics of SocialInfluenceEnv beyond the rules themselves: what is compared, who acts,
rewards, endings, the plain task with no peers, and the PettingZoo conventions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from ipd_zoo import LEARNER, ConstraintSpec, ExternalPeer, parallel_env


def _step(par, learner, **extra):
    return par.step({LEARNER: np.asarray(learner, dtype=np.float64), **extra})


# ---------------------------------------------------------------------- what is compared
def test_deterministic_action_passed_to_step_is_compared(tiny, const_peer):
    """Executed [5, 5], deterministic [0.375, 0.5]; peer at [0, 0]: d = 0.625, not |[5, 5]|.
    The reward still comes from the executed action (a[0] + 0.5 = 5.5)."""
    par = parallel_env(tiny(), [const_peer([0.0, 0.0])], threshold=0.1)
    par.reset(seed=0)
    _, rewards, _, _, infos = par.step({LEARNER: np.array([5.0, 5.0])}, deterministic_action=np.array([0.375, 0.5]))
    assert infos["peer_0"]["distance"] == 0.625
    assert rewards[LEARNER] == 5.5
    # without it, the executed action is compared: |[3, 4]| = 5
    _, _, _, _, infos = _step(par, [3.0, 4.0])
    assert infos["peer_0"]["distance"] == 5.0


def test_set_deterministic_action_applies_to_the_next_step_only(tiny, const_peer):
    par = parallel_env(tiny(), [const_peer([0.0, 0.0])], threshold=0.1)
    par.reset(seed=0)
    par.set_deterministic_action([0.375, 0.5])
    _, rewards, _, _, infos = _step(par, [3.0, 4.0])
    assert infos["peer_0"]["distance"] == 0.625
    assert rewards[LEARNER] == 3.5
    _, _, _, _, infos = _step(par, [3.0, 4.0])  # forgotten after one step
    assert infos["peer_0"]["distance"] == 5.0
    par.set_deterministic_action([0.0, 1.0])
    par.reset(seed=0)  # and forgotten on reset
    _, _, _, _, infos = _step(par, [3.0, 4.0])
    assert infos["peer_0"]["distance"] == 5.0


def test_held_peers_are_never_overridden(tiny, const_peer):
    """Held peers at [0, 0] and [1, 0]; learner at [0.5, 0]. Whatever a library sends for a held
    peer (an action, garbage, None) is ignored: d stays [0.5, 0.5] and each peer's info carries
    its own action."""
    par = parallel_env(tiny(), [const_peer([0.0, 0.0]), const_peer([1.0, 0.0])], threshold=0.1)
    par.reset(seed=0)
    sent = [
        {},
        {"peer_1": np.array([2.0, 0.0])},
        {"peer_0": np.array([0.5, 0.0]), "peer_1": np.array([0.5, 3.0])},
        {"peer_0": None, "peer_1": "not an action"},
    ]
    for extra in sent:
        _, _, _, _, infos = _step(par, [0.5, 0.0], **extra)
        assert [infos["peer_0"]["distance"], infos["peer_1"]["distance"]] == [0.5, 0.5]
        assert infos["peer_0"]["action"].tolist() == [0.0, 0.0]
        assert infos["peer_1"]["action"].tolist() == [1.0, 0.0]
    assert infos["peer_1"]["uniqueness"] == pytest.approx(0.5)


def test_sampling_every_agent_gives_the_same_episode_as_the_learner_alone(peers_for):
    """A generic MARL loop samples an action for every agent; only the learner's may matter."""
    peers = peers_for("Hopper-v5", 3, seed=3)
    runs = []
    for send_all in (False, True):
        par = parallel_env("Hopper-v5", peers, constraint=ConstraintSpec(threshold=1.0, start_step=5), learner_policy="executed")
        par.reset(seed=11)
        for agent in par.possible_agents:
            par.action_space(agent).seed(5)
        rng = np.random.default_rng(2)
        trace = []
        while par.agents:
            actions = {LEARNER: rng.uniform(-1, 1, 3)}
            if send_all:
                actions.update({a: par.action_space(a).sample() for a in par.agents if a != LEARNER})
            obs, rewards, terms, truncs, infos = par.step(actions)
            trace.append((obs[LEARNER].copy(), rewards[LEARNER], terms[LEARNER], truncs[LEARNER],
                          infos[LEARNER]["uniqueness"], [infos[f"peer_{j}"]["distance"] for j in range(3)]))
        runs.append(trace)
    assert len(runs[0]) == len(runs[1]) > 5
    for a, b in zip(*runs):
        assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]


def test_external_peer_needs_a_supplied_action(tiny, const_peer):
    par = parallel_env(tiny(), [ExternalPeer(), const_peer([1.0, 0.0])], threshold=0.1)
    assert par.possible_agents == [LEARNER, "peer_0", "peer_1"]
    par.reset(seed=0)
    with pytest.raises(ValueError, match="peer_0 is an ExternalPeer"):
        _step(par, [0.0, 0.0])
    assert par.task.num_steps == 0  # nothing reached the task
    _, _, _, _, infos = _step(par, [0.0, 0.0], peer_0=np.array([0.0, 2.0]))
    assert [infos["peer_0"]["distance"], infos["peer_1"]["distance"]] == [2.0, 1.0]
    assert infos[LEARNER]["uniqueness"] == 1.0


# ---------------------------------------------------------------------- rewards and endings
def test_rewards_learner_gets_the_task_reward_peers_zero(tiny, const_peer):
    par = parallel_env(tiny(), [const_peer([9.0, 9.0])] * 3, threshold=0.1)
    par.reset(seed=0)
    for x in (0.0, 1.25, -3.0):
        _, rewards, _, _, _ = _step(par, [x, 0.0])
        assert rewards == {LEARNER: x + 0.5, "peer_0": 0.0, "peer_1": 0.0, "peer_2": 0.0}
        assert all(type(r) is float for r in rewards.values())


def test_constraint_termination_ends_the_episode_for_everyone(tiny, const_peer):
    """A copy of the peer (d = 0) with average, tS = 2: ends at t = 3."""
    par = parallel_env(tiny(), [const_peer([0.0, 0.0]), const_peer([5.0, 0.0])],
                       constraint=ConstraintSpec(threshold=0.5, rule="average", start_step=2))
    obs, _ = par.reset(seed=0)
    for t in range(3):
        _, _, terms, truncs, infos = _step(par, [0.0, 0.0])
        assert not any(terms.values()) and not any(truncs.values())
        assert par.agents == par.possible_agents
    obs, rewards, terms, truncs, infos = _step(par, [0.0, 0.0])
    assert terms == dict.fromkeys(par.possible_agents, True)
    assert truncs == dict.fromkeys(par.possible_agents, False)
    assert set(obs) == set(rewards) == set(infos) == set(par.possible_agents)
    assert infos[LEARNER]["constraint_terminated"] is True
    assert infos[LEARNER]["task_terminated"] is False
    assert [infos["peer_0"]["vote"], infos["peer_1"]["vote"]] == [True, False]
    assert par.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        _step(par, [0.0, 0.0])
    assert par.task.num_steps == 4
    obs, infos = par.reset(seed=0)
    assert par.agents == par.possible_agents and obs[LEARNER][0] == 0.0


def test_time_limit_is_a_truncation_not_a_termination(tiny, const_peer):
    par = parallel_env(tiny(max_steps=5), [const_peer([9.0, 9.0])], constraint=ConstraintSpec(threshold=0.1, start_step=0))
    par.reset(seed=0)
    for t in range(4):
        _, _, terms, truncs, _ = _step(par, [0.0, 0.0])
        assert not any(terms.values()) and not any(truncs.values())
    _, _, terms, truncs, infos = _step(par, [0.0, 0.0])
    assert truncs == dict.fromkeys(par.possible_agents, True)
    assert terms == dict.fromkeys(par.possible_agents, False)
    assert infos[LEARNER]["constraint_terminated"] is False and infos[LEARNER]["task_terminated"] is False
    assert par.agents == []
    with pytest.raises(RuntimeError):
        _step(par, [0.0, 0.0])


def test_task_termination_is_reported_as_such(tiny, const_peer):
    par = parallel_env(tiny(terminate_at=3), [const_peer([9.0, 9.0])], threshold=0.1)
    par.reset(seed=0)
    for t in range(3):
        _, _, terms, _, infos = _step(par, [0.0, 0.0])
    assert terms == dict.fromkeys(par.possible_agents, True)
    assert infos[LEARNER]["task_terminated"] is True and infos[LEARNER]["constraint_terminated"] is False
    assert infos[LEARNER]["tiny_t"] == 3  # the task's own info is passed through
    assert par.agents == []


def test_no_peers_is_the_plain_gymnasium_task():
    """Same seed, same actions: observations, rewards, flags and task infos equal gym.make's."""
    plain = gym.make("Hopper-v5")
    social = parallel_env("Hopper-v5", threshold=0.5)
    assert social.possible_agents == [LEARNER]
    assert social.observation_space(LEARNER) == plain.observation_space
    assert social.action_space(LEARNER) == plain.action_space
    rng = np.random.default_rng(0)
    episodes = 0
    for seed in (0, 1, None):
        obs_p, info_p = plain.reset(seed=seed)
        obs_s, info_s = social.reset(seed=seed)
        assert np.array_equal(obs_s[LEARNER], obs_p) and obs_s[LEARNER].dtype == obs_p.dtype
        assert set(info_p) <= set(info_s[LEARNER])
        for t in range(1000):
            action = rng.uniform(-1, 1, size=3).astype(np.float32)
            obs_p, r_p, term_p, trunc_p, info_p = plain.step(action)
            obs_s, r_s, term_s, trunc_s, info_s = social.step({LEARNER: action})
            assert np.array_equal(obs_s[LEARNER], obs_p)
            assert r_s[LEARNER] == r_p
            assert (term_s[LEARNER], trunc_s[LEARNER]) == (term_p, trunc_p)
            assert info_s[LEARNER]["uniqueness"] == float("inf")
            assert info_s[LEARNER]["constraint_terminated"] is False
            assert info_s[LEARNER]["task_terminated"] is bool(term_p)
            for key, value in info_p.items():
                assert np.array_equal(info_s[LEARNER][key], value)
            if term_p or trunc_p:
                break
        assert social.agents == [] and (term_p or trunc_p)
        episodes += 1
    assert episodes == 3
    plain.close()
    social.close()


# ---------------------------------------------------------------------- conventions
def test_pettingzoo_conventions(peers_for):
    peers = peers_for("Hopper-v5", 2)
    par = parallel_env("Hopper-v5", peers, threshold=0.5)
    for key in ("name", "render_modes", "is_parallelizable", "render_fps"):
        assert key in par.metadata
    assert hasattr(par, "render_mode") and par.render_mode is None
    for agent in par.possible_agents:
        assert par.observation_space(agent) is par.observation_space(agent)
        assert par.action_space(agent) is par.action_space(agent)
    assert par.state_space.shape == par.observation_space(LEARNER).shape
    with pytest.raises(RuntimeError):
        par.state()
    obs, infos = par.reset(seed=0)
    assert set(obs) == set(infos) == set(par.possible_agents)
    for agent in par.agents:
        assert obs[agent].dtype == par.observation_space(agent).dtype == np.float64
        assert par.observation_space(agent).contains(obs[agent])
    par.agents.remove("peer_1")  # agents is a copy: possible_agents is untouched ...
    assert par.possible_agents == [LEARNER, "peer_0", "peer_1"]
    par.reset(seed=0)  # ... and reset gives a fresh full list
    assert par.agents == par.possible_agents and par.agents is not par.possible_agents
    state = par.state()
    assert np.array_equal(state, obs[LEARNER]) and state is not obs[LEARNER]
    obs, *_ = par.step({LEARNER: np.zeros(3, dtype=np.float32)})
    assert np.array_equal(par.state(), obs[LEARNER])
    assert par.unwrapped is par
    closed = []
    par.task.close = lambda: closed.append(True)
    par.close()
    assert closed == [True]


def test_render_mode_is_passed_to_the_task():
    """render_mode reaches the task and render() forwards to it (no OpenGL needed: the frame
    itself is not drawn here)."""
    par = parallel_env("Hopper-v5", threshold=0.5, render_mode="rgb_array", width=32, height=24)
    assert par.render_mode == "rgb_array" == par.task.render_mode
    assert "rgb_array" in par.metadata["render_modes"] and par.metadata["render_fps"] == par.task.metadata["render_fps"]
    frame = np.zeros((24, 32, 3), dtype=np.uint8)
    par.task.render = lambda: frame
    assert par.render() is frame
    par.close()
