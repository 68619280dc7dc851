"""PettingZoo compliance of SocialInfluenceEnv and whole-episode determinism under seeding."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test, seed_test

from ipd_zoo import LEARNER, ConstraintSpec, FrozenMLP, StateSample, env, parallel_env
from helpers import needs_gl

TASKS = ("Hopper-v5", "Walker2d-v5", "HalfCheetah-v5")

# Warnings the PettingZoo checkers raise that are expected by design: the learner's name is
# fixed ("learner", not "<descriptor>_<number>") and MuJoCo observation spaces are unbounded.
EXPECTED_WARNINGS = (
    "We recommend agents to be named in the format",
    "minimum observation space value is -infinity",
    "maximum observation space value is infinity",
)


def _unexpected(caught) -> list[str]:
    return [
        str(w.message)
        for w in caught
        if not any(text in str(w.message) for text in EXPECTED_WARNINGS) and "settotalmass" not in str(w.message)
    ]


def _every_checker(make_parallel, make_aec, seed_tests: bool = True) -> list[str]:
    """PettingZoo's parallel_api_test, api_test (AEC) and (unless ``seed_tests`` is off) both
    seed tests; the warnings they raised that are not the checkers' own notes."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        par = make_parallel()
        parallel_api_test(par, num_cycles=60)
        par.close()
        aec = make_aec()
        api_test(aec, num_cycles=20)
        aec.close()
        if seed_tests:
            parallel_seed_test(make_parallel, num_cycles=20)
            seed_test(make_aec, num_cycles=20)
    return _unexpected(caught)


@pytest.mark.parametrize("threshold", [0.0, 10.0], ids=["never-fires", "fires-at-tS"])
@pytest.mark.parametrize("num_peers", [0, 1, 3])
@pytest.mark.parametrize("task", TASKS)
def test_pettingzoo_api(task, num_peers, threshold, peers_for, task_dims):
    """parallel_api_test, api_test (AEC) and both seed tests, with and without constraint terminations."""
    peers = peers_for(task, num_peers)
    # The checkers send random actions with no deterministic action: compare those on purpose.
    spec = ConstraintSpec(threshold=threshold if num_peers else 0.0, start_step=5)
    kwargs = dict(constraint=spec, learner_policy="executed") if num_peers else dict(constraint=spec)

    def make_parallel():
        return parallel_env(task, peers, **kwargs)

    probe = make_parallel()
    assert probe.possible_agents == [LEARNER] + [f"peer_{j}" for j in range(num_peers)]
    assert (probe.obs_dim, probe.act_dim) == task_dims[task]
    probe.close()
    assert _every_checker(make_parallel, lambda: env(task, peers, **kwargs)) == []

    if num_peers and threshold > 0:
        # The "fires-at-tS" variant really ends episodes by the constraint (so the checkers above
        # exercised that path): with r0 = 10 the cumulative margin is < -b at t = tS = 5.
        par = make_parallel()
        obs, _ = par.reset(seed=0)
        for t in range(6):
            assert par.agents, f"ended early at t={t - 1}"
            _, _, terms, _, infos = par.step({LEARNER: np.zeros(par.act_dim, dtype=np.float32)})
        assert infos[LEARNER]["constraint_terminated"] and all(terms.values()) and par.agents == []
        par.close()


def _with_std(peer, std):
    """``peer`` frozen again with an action std (what metric ``w2`` reads)."""
    return FrozenMLP.from_arrays({**peer.to_arrays(), "action_std": np.asarray(std)}, peer.activations, peer.obs_clip)


@pytest.mark.parametrize("threshold", [0.0, 10.0], ids=["never-fires", "fires-at-tS"])
@pytest.mark.parametrize("channel", ["learner_policy", "paired_action"])
@pytest.mark.parametrize("metric", ["w2"])
def test_pettingzoo_api_gaussian_metric(metric, channel, threshold, peers_for):
    """The Gaussian metric through parallel_api_test, api_test (AEC) and both seed tests: the
    learner's [mean, std] from a policy, or carried in the (3 A,) paired action the checkers sample."""
    task = "Hopper-v5"
    peers = [_with_std(p, np.full(3, 0.5 + j)) for j, p in enumerate(peers_for(task, 2))]
    spec = ConstraintSpec(threshold=threshold, start_step=5, metric=metric)
    gaussian = np.r_[np.zeros(3), np.full(3, 0.7)]
    kwargs = (dict(constraint=spec, learner_policy=lambda obs: gaussian) if channel == "learner_policy"
              else dict(constraint=spec, paired_action=True))

    def make_parallel():
        return parallel_env(task, peers, **kwargs)

    assert make_parallel().action_space(LEARNER).shape == ((9,) if channel == "paired_action" else (3,))
    assert _every_checker(make_parallel, lambda: env(task, peers, **kwargs)) == []

    if threshold > 0:  # the checkers exercised constraint terminations: r0 = 10 ends it at t = tS = 5
        par = make_parallel()
        par.reset(seed=0)
        action = np.zeros(3) if channel == "learner_policy" else np.r_[np.zeros(3), gaussian]
        for t in range(6):
            assert par.agents, f"ended early at t={t - 1}"
            _, _, terms, _, infos = par.step({LEARNER: action.astype(np.float32)})
        assert infos[LEARNER]["constraint_terminated"] and all(terms.values())
        par.close()


def _visited_states(task: str, count: int = 200) -> StateSample:
    """States of short random episodes of ``task``, with their time steps."""
    import gymnasium as gym

    sim = gym.make(task)
    obs, _ = sim.reset(seed=0)
    visited, steps, t = [], [], 0
    while len(visited) < count:
        visited.append(obs)
        steps.append(t)
        obs, _, terminated, truncated, _ = sim.step(sim.action_space.sample() * 0.2)
        t += 1
        if terminated or truncated or t == 50:
            obs, _ = sim.reset(seed=len(visited))
            t = 0
    sim.close()
    return StateSample(np.array(visited), np.array(steps))


@pytest.mark.parametrize("metric", ["state", "state-kernel"])
@pytest.mark.parametrize("threshold", [0.0, 10.0], ids=["never-fires", "fires-at-tS"])
@pytest.mark.parametrize("num_peers", [1, 3])
def test_pettingzoo_api_state_metric(num_peers, threshold, metric, peers_for):
    """Peers judged by the states they visited (``metric="state"`` or ``"state-kernel"``): no
    deterministic action is needed, so the checkers' random actions are all the learner gives. The
    seed tests run too: a state peer's info has no ``action`` (it runs no policy), so equal infos
    compare equal."""
    task = "Hopper-v5"
    sample = _visited_states(task)
    peers = [dataclasses.replace(p, states=sample) for p in peers_for(task, num_peers)]
    spec = ConstraintSpec(threshold=threshold, start_step=5, metric=metric)

    def make_parallel():
        return parallel_env(task, peers, constraint=spec)

    assert _every_checker(make_parallel, lambda: env(task, peers, constraint=spec)) == []
    if threshold > 0:  # r0 = 10 (standard deviations; the kernel form is at most 1): the cumulative margin ends it at t = tS = 5
        par = make_parallel()
        par.reset(seed=0)
        for t in range(6):
            assert par.agents, f"ended early at t={t - 1}"
            _, _, terms, _, infos = par.step({LEARNER: np.zeros(3, dtype=np.float32)})
        assert infos[LEARNER]["constraint_terminated"] and all(terms.values())
        par.close()


# ---------------------------------------------------------------------- determinism
def _run_episode(par, seed, action_seed, max_steps=400):
    """One whole episode with seeded learner actions and a seeded deterministic action."""
    rng = np.random.default_rng(action_seed)
    trace = []
    obs, infos = par.reset(seed=seed)
    trace.append(("reset", obs, infos))
    for _ in range(max_steps):
        noise = rng.normal(scale=0.3, size=par.act_dim)
        mu = np.tanh(rng.normal(scale=0.5, size=par.act_dim))
        action = np.clip(mu + noise, -1.0, 1.0).astype(np.float32)
        out = par.step({LEARNER: action}, deterministic_action=mu)
        trace.append(("step", *out))
        if not par.agents:
            break
    return trace


def _assert_same_trace(a, b):
    assert len(a) == len(b), f"episode lengths differ: {len(a) - 1} vs {len(b) - 1} steps"
    for t, (x, y) in enumerate(zip(a, b)):
        assert x[0] == y[0]
        for part, (u, v) in enumerate(zip(x[1:], y[1:])):
            assert data_equivalence(u, v, exact=True), f"entry {t}, part {part}: {u} != {v}"


@pytest.mark.parametrize(
    "task, threshold, max_steps",
    [("Hopper-v5", 1.2, 400), ("HalfCheetah-v5", 2.0, 150)],  # r0 tuned so both endings occur
)
def test_whole_episode_determinism(task, threshold, max_steps, peers_for):
    """Two envs, same seeds and actions: identical observations, rewards, flags and infos over
    several full episodes, including a repeated reset with the same seed and an unseeded reset."""
    peers = peers_for(task, 2, seed=5)
    kwargs = dict(constraint=ConstraintSpec(threshold=threshold, start_step=10))
    env1, env2 = parallel_env(task, peers, **kwargs), parallel_env(task, peers, **kwargs)
    schedule = [(3, 0), (3, 0), (None, 1), (11, 2), (3, 3)]
    traces1, traces2 = [], []
    for seed, action_seed in schedule:
        traces1.append(_run_episode(env1, seed, action_seed, max_steps))
        traces2.append(_run_episode(env2, seed, action_seed, max_steps))
    for a, b in zip(traces1, traces2):
        _assert_same_trace(a, b)
    # reset(seed=3) twice with the same actions replays the episode exactly
    _assert_same_trace(traces1[0], traces1[1])
    # ... while a different seed gives a different first observation
    assert not np.array_equal(traces1[0][0][1][LEARNER], traces1[3][0][1][LEARNER])
    # the schedule covers episodes ended by the constraint and episodes that were not
    # (ended by the task for Hopper, or still running at the step cap for HalfCheetah)
    by_constraint = [tr[-1][5][LEARNER]["constraint_terminated"] for tr in traces1]
    assert any(by_constraint) and not all(by_constraint)
    for tr, fired in zip(traces1, by_constraint):
        if fired:
            assert tr[-1][3][LEARNER] and not tr[-1][5][LEARNER]["task_terminated"]
    env1.close()
    env2.close()


# ---------------------------------------------------------------------- rendering
@pytest.mark.slow  # ~10 s: five envs, twenty frames
@needs_gl
def test_pettingzoo_render_test_passes_headless(peers_for, monkeypatch):
    """PettingZoo's render_test asks for render_mode="human" first: with no display the env
    accepts it and opens no window (render() is None), then every advertised mode renders."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    peers = peers_for("Hopper-v5", 1)

    def make(render_mode=None):
        return env("Hopper-v5", peers, threshold=0.5, learner_policy="executed", render_mode=render_mode)

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="render_mode='human' but there is no display")
        render_test(make)
    probe = make()
    assert "human" in probe.metadata["render_modes"]  # so render_test above exercised it
    probe.close()
