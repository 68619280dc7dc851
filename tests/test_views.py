"""Every view of the env tells the same story, and each PettingZoo / Gymnasium promise holds.

Views: the ParallelEnv (peers as agents and learner-only), the native AEC env (both forms),
the single-agent env (direct and through ``gymnasium.make("ipd_zoo/...")``) and the vector env.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import ipd_zoo
from ipd_zoo import LEARNER, ConstraintSpec, ExternalPeer, SocialInfluenceVectorEnv, env, learner_env, make_vector_task, parallel_env

HOPPER = "Hopper-v5"
SETTINGS = dict(constraint=ConstraintSpec(threshold=0.5, start_step=10))


def _actions(peers, steps: int, close: bool, seed: int = 0):
    """Per-step functions of the observation: (executed, deterministic) actions.

    ``close``: play near peer_0 (the constraint ends the episode); otherwise at random (Hopper falls).
    """
    rng = np.random.default_rng(seed)
    noise = rng.normal(scale=0.05, size=(steps, 3))
    explore = rng.normal(scale=0.1, size=(steps, 3))
    rand = rng.uniform(-1, 1, size=(steps, 3))

    def at(t: int, obs: np.ndarray):
        mu = np.clip(peers[0](obs[None])[0] + noise[t], -1, 1) if close else rand[t]
        return np.clip(mu + explore[t], -1, 1), mu

    return at


def _trace_parallel(peers, at, **kwargs):
    par = parallel_env(HOPPER, peers, **SETTINGS, **kwargs)
    obs, _ = par.reset(seed=3)
    trace = []
    t = 0
    while par.agents:
        action, mu = at(t, obs[LEARNER])
        obs, rew, term, trunc, infos = par.step({LEARNER: action}, deterministic_action=mu)
        info = infos[LEARNER]
        dist = info["peers"]["distance"] if "peers" in info else [infos[f"peer_{j}"]["distance"] for j in range(3)]
        trace.append((obs[LEARNER].copy(), rew[LEARNER], term[LEARNER], trunc[LEARNER], info["uniqueness"], list(dist)))
        t += 1
    return trace


def _trace_aec(peers, at, **kwargs):
    aec = env(HOPPER, peers, **SETTINGS, **kwargs)
    aec.reset(seed=3)
    trace, t, seen = [], 0, {}
    for agent in aec.agent_iter():
        obs, reward, term, trunc, info = aec.last()
        if agent != LEARNER:
            seen[agent] = info["distance"]  # the peers' figures of the step just played
        elif t > 0:
            dist = info["peers"]["distance"] if "peers" in info else [seen[f"peer_{j}"] for j in range(3)]
            trace.append((obs, reward, term, trunc, info["uniqueness"], list(dist)))
        if term or trunc:
            aec.step(None)
            continue
        if agent != LEARNER:
            aec.step(None)  # held peers take any action or None
            continue
        action, mu = at(t, obs)
        aec.unwrapped.set_deterministic_action(mu)
        aec.step(action)
        t += 1
    return trace


def _trace_single(peers, at, make):
    single = make()
    obs, _ = single.reset(seed=3)
    trace, t, done = [], 0, False
    while not done:
        action, mu = at(t, obs)
        single.unwrapped.set_deterministic_action(mu)
        obs, reward, term, trunc, info = single.step(action)
        trace.append((obs.copy(), reward, term, trunc, info["uniqueness"], list(info["peers"]["distance"])))
        done, t = term or trunc, t + 1
    return trace


def _trace_vector(peers, at):
    vec = SocialInfluenceVectorEnv(make_vector_task(HOPPER, 1), peers, **SETTINGS)
    obs, _ = vec.reset(seed=3)
    trace, t = [], 0
    while True:
        action, mu = at(t, obs[0])
        obs, reward, term, trunc, info = vec.step(action[None], mu[None])
        last = info["final_obs"][0] if (term[0] or trunc[0]) else obs[0]
        trace.append((np.asarray(last).copy(), float(reward[0]), bool(term[0]), bool(trunc[0]),
                      float(info["uniqueness"][0]), list(info["peer_distance"][0])))
        t += 1
        if term[0] or trunc[0]:
            return trace


@pytest.mark.parametrize("close", [True, False], ids=["constraint-ends", "task-ends"])
def test_every_view_gives_the_same_episode(peers_for, close):
    peers = peers_for(HOPPER, 3, seed=2)
    at = _actions(peers, 1000, close)
    reference = _trace_parallel(peers, at)
    views = {
        "parallel, learner-only": _trace_parallel(peers, at, peers_as_agents=False),
        "aec": _trace_aec(peers, at),
        "aec, learner-only": _trace_aec(peers, at, peers_as_agents=False),
        "learner_env": _trace_single(peers, at, lambda: learner_env(HOPPER, peers, **SETTINGS)),
        "gymnasium.make": _trace_single(peers, at, lambda: gym.make("ipd_zoo/Hopper-v5", peers=peers, **SETTINGS)),
        "vector": _trace_vector(peers, at),
    }
    assert len(reference) > SETTINGS["constraint"].start_step
    ended_by = "constraint" if close else "task"
    assert reference[-1][2], f"the {ended_by} should end the reference episode"
    for name, trace in views.items():
        assert len(trace) == len(reference), name
        for t, (a, b) in enumerate(zip(reference, trace)):
            np.testing.assert_array_equal(a[0], b[0], err_msg=f"{name}, t={t}")
            assert a[1:4] == b[1:4], f"{name}, t={t}"
            assert b[4] == pytest.approx(a[4], rel=1e-12), f"{name}, t={t}"
            np.testing.assert_allclose(b[5], a[5], rtol=1e-12, err_msg=f"{name}, t={t}")


def test_aec_credits_the_learner_and_takes_none_for_peers(peers_for):
    peers = peers_for(HOPPER, 2)
    aec = env(HOPPER, peers, threshold=0.5, learner_policy="executed")
    assert aec.possible_agents == ["peer_0", "peer_1", LEARNER]  # peers' turns first
    aec.reset(seed=0)
    par = parallel_env(HOPPER, peers, threshold=0.5, learner_policy="executed")
    par.reset(seed=0)
    rng = np.random.default_rng(1)
    seen, played = [], []
    for agent in aec.agent_iter():
        obs, reward, term, trunc, _ = aec.last()
        if agent == LEARNER:
            seen.append(reward)
        else:
            assert reward == 0.0  # the learner's reward never lands on a peer
        if term or trunc or agent != LEARNER:
            aec.step(None)
        else:
            action = rng.uniform(-1, 1, 3)
            aec.step(action)
            played.append(par.step({LEARNER: action})[1][LEARNER])
    assert len(played) > 5 and seen[0] == 0.0 and seen[1:] == played  # each reward read on the learner's next turn


def test_learner_policy_precedence_and_the_warning(tiny, const_peer):
    """step(deterministic_action=) > set_deterministic_action > learner_policy > executed (warned once)."""
    peer = const_peer([0.0, 0.0])
    par = parallel_env(tiny(), [peer], threshold=0.1, learner_policy=lambda obs: np.array([0.0, 2.0]))
    par.reset(seed=0)

    def distance(**kwargs):
        return par.step({LEARNER: np.array([3.0, 4.0])}, **kwargs)[4]["peer_0"]["distance"]

    assert distance() == 2.0  # the policy
    par.set_deterministic_action([0.0, 1.0])
    assert distance() == 1.0  # set beats the policy
    par.set_deterministic_action([0.0, 1.0])
    assert distance(deterministic_action=[0.0, 0.5]) == 0.5  # the explicit one beats both
    par.set_learner_policy(None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert distance() == 5.0 and distance() == 5.0
    messages = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    assert len(messages) == 1 and "learner_policy" in messages[0]  # once per env, naming the fix
    par.set_learner_policy("executed")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert distance() == 5.0  # on purpose: silent
    with pytest.raises(ValueError, match="learner_policy's action has shape"):
        par.set_learner_policy(lambda obs: np.zeros(3))
        distance()


def test_no_warning_without_peers_and_a_warning_for_a_useless_threshold(tiny):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        par = parallel_env(tiny())
        par.reset(seed=0)
        par.step({LEARNER: np.zeros(2)})
    with pytest.warns(UserWarning, match="no peers"):
        parallel_env(tiny(), [], threshold=0.6)
    with pytest.raises(ValueError, match="threshold= is required"):
        parallel_env(tiny(), [lambda obs: obs])


def _types(info: dict) -> dict:
    """Each value's type, and for arrays their dtype and shape too (what a spec is built from)."""
    return {
        key: (type(value), value.dtype, value.shape) if isinstance(value, np.ndarray) else type(value)
        for key, value in info.items()
        if not isinstance(value, dict)
    } | {key: _types(value) for key, value in info.items() if isinstance(value, dict)}


@pytest.mark.parametrize("dtype", [np.float32, np.float64, list], ids=["float32", "float64", "list"])
def test_reset_and_step_infos_have_the_same_keys_and_types(peers_for, dtype):
    """Hopper's ``reward_ctrl`` follows the action's dtype; every view gives it (and every other
    key) the same type at reset and at each step, whatever the caller's action is."""
    peers = peers_for(HOPPER, 2)
    action = [0.1, -0.2, 0.3] if dtype is list else np.array([0.1, -0.2, 0.3], dtype=dtype)
    for kwargs in (dict(), dict(peers_as_agents=False)):
        par = parallel_env(HOPPER, peers, threshold=0.5, learner_policy="executed", **kwargs)
        _, reset_infos = par.reset(seed=0)
        _, _, _, _, step_infos = par.step({LEARNER: action})
        assert set(reset_infos) == set(step_infos) == set(par.possible_agents)
        for agent in par.possible_agents:
            assert _types(reset_infos[agent]) == _types(step_infos[agent]), agent
        assert type(step_infos[LEARNER]["reward_ctrl"]) is np.float64
        par.close()
    aec = env(HOPPER, peers, threshold=0.5, learner_policy="executed")
    aec.reset(seed=0)
    reset_types = {agent: _types(aec.infos[agent]) for agent in aec.agents}
    for agent in aec.agent_iter(3):  # peer_0, peer_1, then the learner moves the task
        aec.step(action if agent == LEARNER else None)
    assert {agent: _types(aec.infos[agent]) for agent in aec.agents} == reset_types
    single = learner_env(HOPPER, peers, threshold=0.5, learner_policy="executed")
    _, reset_info = single.reset(seed=0)
    assert _types(single.step(action)[4]) == _types(reset_info)
    vec = SocialInfluenceVectorEnv(make_vector_task(HOPPER, 2), peers, threshold=0.5, learner_policy="executed")
    _, vec_reset = vec.reset(seed=0)
    _, _, _, _, vec_step = vec.step(np.array([action] * 2, dtype=None if dtype is list else dtype))
    shared = set(vec_reset) & set(vec_step)
    assert shared >= {"x_position", "z_distance_from_origin"}
    assert {key: _types(vec_reset)[key] for key in shared} == {key: _types(vec_step)[key] for key in shared}


def test_peer_action_in_infos_is_the_frozen_peers_own(peers_for):
    peers = peers_for(HOPPER, 2)
    par = parallel_env(HOPPER, peers, threshold=0.5, learner_policy="executed")
    obs, infos = par.reset(seed=0)
    for j in range(2):  # at reset: the action on s_0
        np.testing.assert_allclose(infos[f"peer_{j}"]["action"], peers[j](obs[LEARNER][None])[0], rtol=1e-12)
    for _ in range(5):
        s_t = obs[LEARNER].copy()
        action = np.full(3, 0.3)
        obs, _, _, _, infos = par.step({LEARNER: action, "peer_0": np.ones(3), "peer_1": None})
        for j in range(2):
            own = peers[j](s_t[None])[0]  # alone; the env evaluates the peers stacked (rounding differs)
            np.testing.assert_allclose(infos[f"peer_{j}"]["action"], own, rtol=1e-12)
            assert infos[f"peer_{j}"]["distance"] == pytest.approx(np.linalg.norm(action - own))


def test_max_cycles_follows_pettingzoo(peers_for):
    from types import SimpleNamespace

    from pettingzoo.test import max_cycles_test

    peers = peers_for(HOPPER, 2)
    kwargs = dict(threshold=0.0, learner_policy="executed")
    max_cycles_test(
        SimpleNamespace(
            parallel_env=lambda max_cycles: parallel_env(HOPPER, peers, max_cycles=max_cycles, **kwargs),
            env=lambda max_cycles: env(HOPPER, peers, max_cycles=max_cycles, **kwargs),
        )
    )
    par = parallel_env(HOPPER, peers, max_cycles=3, **kwargs)
    par.reset(seed=0)
    for _ in range(3):
        _, _, terms, truncs, _ = par.step({LEARNER: np.zeros(3)})
    assert all(truncs.values()) and not any(terms.values())  # a time limit stays a truncation
    with pytest.raises(ValueError, match="max_cycles must be a positive integer"):
        parallel_env(HOPPER, peers, max_cycles=0, **kwargs)


def test_render_takes_any_arguments_and_human_falls_back_without_a_display(monkeypatch):
    par = parallel_env(HOPPER)
    assert par.render("rgb_array") is None  # no render mode was asked for: nothing to draw
    assert "human" in par.metadata["render_modes"]  # accepted everywhere (headless: no window)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.warns(UserWarning, match="render_mode='human' but there is no display .*no window will open"):
        human = parallel_env(HOPPER, render_mode="human")
    assert human.render_mode == "human" and human.task.render_mode is None  # MuJoCo opens no window
    human.reset(seed=0)
    human.step({LEARNER: np.zeros(3)})
    assert human.render() is None
    with pytest.warns(UserWarning, match="no display"):
        single = learner_env(HOPPER, render_mode="human")
    assert single.render_mode == "human" and single.render() is None


def test_returned_observations_are_not_the_envs_state(tiny, obs_peer):
    par = parallel_env(tiny(), [obs_peer(1.0)], threshold=0.1, learner_policy="executed")
    obs, _ = par.reset(seed=0)
    obs[LEARNER][0] = 100.0  # a caller scribbling on what it was given
    _, _, _, _, infos = par.step({LEARNER: np.zeros(2)})
    assert infos["peer_0"]["action"][0] == 0.0  # the peer still saw s_0 = [0, z]
    assert par.state()[0] == 1.0


def test_peers_from_a_store_path(tmp_path, make_mlp):
    store = ipd_zoo.Population(tmp_path / "pop", task=HOPPER, create=True)
    for seed in range(2):
        store.freeze(make_mlp(seed, 11, 3), name=f"m{seed}")
    par = parallel_env(HOPPER, str(tmp_path / "pop"), threshold=0.5)
    assert par.num_peers == 2 and par.possible_agents == [LEARNER, "peer_0", "peer_1"]
    vec = SocialInfluenceVectorEnv(make_vector_task(HOPPER, 2), tmp_path / "pop", threshold=0.5)
    assert vec.num_peers == 2
    with pytest.raises(ValueError, match="holds peers for Hopper-v5, not Walker2d-v5"):
        parallel_env("Walker2d-v5", str(tmp_path / "pop"), threshold=0.5)
    with pytest.raises((FileNotFoundError, ipd_zoo.PopulationError), match="no population store"):
        parallel_env(HOPPER, str(tmp_path / "typo"), threshold=0.5)


def test_gymnasium_ids_and_sb3_make_vec_env(peers_for):
    peers = peers_for(HOPPER, 2)
    made = gym.make("ipd_zoo/Hopper-v5", peers=peers, threshold=0.5, learner_policy="executed")
    assert made.unwrapped.num_peers == 2
    _, info = made.reset(seed=0)
    assert info["peers"]["action"].shape == (2, 3)
    assert "ipd_zoo/Walker2d-v5" in gym.registry and "ipd_zoo/HalfCheetah-v5" in gym.registry
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env

    vec = make_vec_env("ipd_zoo/Hopper-v5", n_envs=2, seed=0, env_kwargs=dict(peers=peers, threshold=0.5))
    vec.reset()
    _, _, _, infos = vec.step(np.zeros((2, 3)))
    assert infos[0]["peers"]["distance"].shape == (2,)
    assert sb3 is not None


def test_vector_env_is_a_gymnasium_vector_env_with_final_info(tiny, const_peer):
    vec = SocialInfluenceVectorEnv(
        make_vector_task(tiny(), 2), [const_peer([0.0, 0.0])], constraint=ConstraintSpec(threshold=1.0, rule="average", start_step=0)
    )
    assert isinstance(vec, gym.vector.VectorEnv)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    wrapped = gym.wrappers.vector.RecordEpisodeStatistics(vec)  # Gymnasium's vector wrappers apply
    wrapped.reset(seed=0)
    mu = np.array([[0.0, 0.0], [5.0, 0.0]])  # copy 0 copies the peer, copy 1 does not
    wrapped.unwrapped.set_deterministic_actions(mu)
    wrapped.step(np.zeros((2, 2)))  # t = 0
    wrapped.unwrapped.set_deterministic_actions(mu)
    _, _, term, trunc, infos = wrapped.step(np.zeros((2, 2)))  # t = 1 > tS: copy 0 ends
    assert term.tolist() == [True, False] and not trunc.any()
    assert infos["_final_obs"].tolist() == [True, False] and infos["_final_info"].tolist() == [True, False]
    assert infos["final_info"]["constraint_terminated"][0] and infos["final_info"]["uniqueness"][0] == 0.0
    assert infos["final_obs"][0].tolist()[0] == 2.0  # s_2 of the finished episode
    assert infos["episode"]["l"][0] == 2  # RecordEpisodeStatistics saw the ending
    with pytest.raises(ValueError, match="ExternalPeer"):
        SocialInfluenceVectorEnv(make_vector_task(tiny(), 2), [ExternalPeer()], threshold=0.1)


class _ProbPeer:
    """A Discrete-task peer: fixed action probabilities."""

    def __init__(self, probs):
        self.probs = np.asarray(probs, dtype=np.float64)

    def __call__(self, obs):
        return np.tile(self.probs, (len(obs), 1))

    def action_probabilities(self, obs):
        return self(obs)


def test_discrete_tasks_on_every_view():
    """CartPole: D_TV between the learner's action (one-hot) and the peer's probabilities."""
    peers = [_ProbPeer([0.75, 0.25])]
    settings = dict(threshold=0.1, learner_policy="executed")
    par = parallel_env("CartPole-v1", peers, **settings)
    par.reset(seed=0)
    _, _, _, _, infos = par.step({LEARNER: np.int64(1)})
    assert infos["peer_0"]["distance"] == pytest.approx(1.5)  # |0.75 - 0| + |0.25 - 1|
    single = learner_env("CartPole-v1", peers, **settings)
    single.reset(seed=0)
    assert single.step(np.int64(0))[4]["peers"]["distance"][0] == pytest.approx(0.5)
    vec = SocialInfluenceVectorEnv(make_vector_task("CartPole-v1", 2), peers, **settings)
    vec.reset(seed=0)
    _, _, _, _, info = vec.step(np.array([0, 1]))
    np.testing.assert_allclose(info["peer_distance"][:, 0], [0.5, 1.5])
    vec.set_deterministic_actions(np.array([[0.75, 0.25], [0.5, 0.5]]))
    _, _, _, _, info = vec.step(np.array([0, 1]))
    np.testing.assert_allclose(info["peer_distance"][:, 0], [0.0, 0.5])


def test_gymnasium_make_without_importing_ipd_zoo_first():
    """Issue 19 item 4. Gymnasium >= 1.0 loads no plugin entry points at import, so an id
    can only be made without importing ipd-zoo through the ``ipd_zoo:`` module prefix;
    this runs in a fresh interpreter that imports gymnasium alone."""
    import subprocess
    import sys

    code = (
        "import sys, gymnasium as gym, numpy as np\n"
        "assert 'ipd_zoo' not in sys.modules\n"
        "assert not hasattr(gym.envs.registration, 'load_plugin_envs')  # no plugin system to hook into\n"
        "peer = lambda obs: np.zeros((len(obs), 3))\n"
        "made = gym.make('ipd_zoo:ipd_zoo/Hopper-v5', peers=[peer], threshold=0.5, learner_policy='executed')\n"
        "made.reset(seed=0)\n"
        "print(made.step(np.zeros(3))[4]['peers']['distance'][0])\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "0.0"
