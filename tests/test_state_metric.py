"""Peers that carry their own states, and the constraint's ``metric="state"`` and
``metric="state-kernel"`` (issue 17 items 1, 2)."""

from __future__ import annotations

import hashlib
import io
import json
import subprocess
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import ipd_zoo
from ipd_zoo import LEARNER, ConstraintSpec, FrozenMLP, Population, PopulationError, StateSample
from ipd_zoo.envs.state_scorer import KERNEL_STATES, STATE_FORMS, StateScorer, kernel_bandwidth, standardisation
from cli_helpers import PYTHON, assert_one_line_error

OBS_DIM = 4


def _mlp(obs_dim: int = OBS_DIM, act_dim: int = 2, seed: int = 0) -> FrozenMLP:
    rng = np.random.default_rng(seed)
    return FrozenMLP([rng.normal(size=(obs_dim, 8)), rng.normal(size=(8, act_dim))], [np.zeros(8), np.zeros(act_dim)],
                     ["tanh", "tanh"])


def _sample(n: int = 60, seed: int = 0, obs_dim: int = OBS_DIM, shift: float = 0.0) -> StateSample:
    rng = np.random.default_rng(seed)
    return StateSample(rng.normal(size=(n, obs_dim)) + shift, np.arange(n) % 20, rng.normal(size=(n, 3)))


class ReplayTask(gym.Env):
    """A task whose observations are a fixed sequence of states (a scripted learner's trajectory)."""

    def __init__(self, states: np.ndarray):
        self.states = np.asarray(states, dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.states.shape[1],), np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.states[0].copy(), {}

    def step(self, action):
        self.t += 1
        return self.states[self.t].copy(), 0.0, False, self.t == len(self.states) - 1, {}


# ---------------------------------------------------------------------- the store
def _store_with_sample(tmp_path, sample=None) -> tuple[Population, StateSample]:
    sample = _sample() if sample is None else sample
    store = Population(tmp_path / "store", create=True)
    store.freeze(_mlp(), states=sample)
    store.close()
    return store, sample


def test_the_state_sample_round_trips_through_the_store(tmp_path):
    _, sample = _store_with_sample(tmp_path)
    folder = tmp_path / "store" / "members" / "member_000"
    record = json.loads((folder / "member.json").read_text())
    assert record["states_sha256"] == hashlib.sha256((folder / "states.npz").read_bytes()).hexdigest()
    loaded = Population(tmp_path / "store")
    (peer,) = loaded.peers()
    assert peer.states is not None and loaded["member_000"].policy.states is not None
    for key in ("obs", "steps", "qpos"):
        np.testing.assert_array_equal(getattr(peer.states, key), getattr(sample, key))
    assert peer.states.steps.dtype == np.int64


def test_a_corrupted_sample_is_refused_naming_the_member_and_file(tmp_path):
    _store_with_sample(tmp_path)
    path = tmp_path / "store" / "members" / "member_000" / "states.npz"
    blob = bytearray(path.read_bytes())
    blob[-40] ^= 0xFF
    path.write_bytes(bytes(blob))
    with pytest.raises(PopulationError, match=r"member 'member_000': .*states\.npz is corrupt: sha256"):
        Population(tmp_path / "store")


def test_a_pickled_sample_is_refused_even_with_a_matching_checksum(tmp_path):
    _store_with_sample(tmp_path)
    folder = tmp_path / "store" / "members" / "member_000"
    buffer = io.BytesIO()
    np.savez(buffer, obs=np.array([{"a": 1}, {"b": 2}], dtype=object), steps=np.arange(2))  # pickled objects
    (folder / "states.npz").write_bytes(buffer.getvalue())
    record = json.loads((folder / "member.json").read_text())
    record["states_sha256"] = hashlib.sha256(buffer.getvalue()).hexdigest()
    (folder / "member.json").write_text(json.dumps(record))
    with pytest.raises(PopulationError, match=r"states\.npz does not hold a valid state sample \(ValueError: .*pickle"):
        Population(tmp_path / "store")


def test_a_sample_the_record_does_not_list_is_refused(tmp_path):
    _store_with_sample(tmp_path)
    folder = tmp_path / "store" / "members" / "member_000"
    record = json.loads((folder / "member.json").read_text())
    del record["states_sha256"]
    (folder / "member.json").write_text(json.dumps(record))
    with pytest.raises(PopulationError, match=r"states\.npz is not recorded in member\.json"):
        Population(tmp_path / "store")


def test_a_store_without_samples_loads_and_the_state_metric_names_the_peer(tmp_path):
    store = Population(tmp_path / "old", create=True)
    store.freeze(_mlp())  # as every member was frozen before samples existed
    store.close()
    loaded = Population(tmp_path / "old")
    assert [p.states for p in loaded.peers()] == [None]
    assert not (tmp_path / "old" / "members" / "member_000" / "states.npz").exists()
    task = lambda: ReplayTask(np.zeros((5, OBS_DIM)))  # noqa: E731
    with pytest.raises(ValueError, match=r"peer_0 \(FrozenMLP\) carries no state sample: metric 'state'"):
        ipd_zoo.parallel_env(task, loaded.peers(), constraint=ConstraintSpec(metric="state"))


# ---------------------------------------------------------------------- the metric
def test_the_batched_tree_gives_each_peers_own_nearest_distance():
    samples = [_sample(seed=s, shift=3.0 * s) for s in range(4)]
    scorer = StateScorer(samples, OBS_DIM)
    rng = np.random.default_rng(9)
    obs = np.concatenate([rng.normal(size=(20, OBS_DIM)) * 3, np.full((1, OBS_DIM), 1e7)])  # one far beyond the gap
    got = scorer(obs)
    for j, sample in enumerate(samples):
        mean, scale = standardisation(sample)
        z, zs = (obs - mean) / scale, (sample.obs - mean) / scale
        brute = np.sqrt(((z[:, None] - zs[None]) ** 2).sum(-1)).min(axis=1) / np.sqrt(OBS_DIM)
        np.testing.assert_allclose(got[:, j], brute, rtol=1e-12)


def _replay(trajectory: np.ndarray, peer: StateSample, spec: ConstraintSpec, each_step=None):
    """Play a scripted learner along ``trajectory`` with ``peer`` watching until the episode
    ends: the last step's index, terminations and infos (``each_step(infos)`` after every step)."""
    par = ipd_zoo.parallel_env(lambda: ReplayTask(trajectory), [peer], constraint=spec)
    par.reset(seed=0)
    t = -1
    while par.agents:
        t += 1
        _, _, terms, _, infos = par.step({LEARNER: np.zeros(2, dtype=np.float32)})
        if each_step is not None:
            each_step(infos)
    return t, terms, infos


def test_the_kernel_form_is_one_minus_the_mean_gaussian_similarity_at_the_median_distance():
    """By hand: each peer's standardised states, its median pairwise distance as the bandwidth, and
    the mean kernel over at most KERNEL_STATES of its states, evenly spaced (here one peer is larger
    than that, so the thinning is exercised too)."""
    samples = [StateSample(np.random.default_rng(s).normal(size=(n, OBS_DIM)) * (1 + s) + 2.0 * s, np.arange(n))
               for s, n in ((0, 60), (1, KERNEL_STATES + 301))]
    scorer = StateScorer(samples, OBS_DIM, form="kernel")
    obs = np.concatenate([samples[0].obs[:3], np.random.default_rng(7).normal(size=(6, OBS_DIM)) * 4])
    got = scorer(obs)
    for j, sample in enumerate(samples):
        mean, scale = standardisation(sample)
        zs = (sample.obs - mean) / scale
        if len(zs) > KERNEL_STATES:
            zs = zs[np.linspace(0, len(zs) - 1, KERNEL_STATES).astype(int)]
        pairwise = np.sqrt(((zs[:, None] - zs[None]) ** 2).sum(-1))[np.triu_indices(len(zs), 1)]
        h = np.median(pairwise)
        assert kernel_bandwidth(zs) == pytest.approx(h, rel=1e-6)  # the Gram form rounds
        z = (obs - mean) / scale
        expected = 1.0 - np.exp(-((z[:, None] - zs[None]) ** 2).sum(-1) / (2 * h * h)).mean(axis=1)
        np.testing.assert_allclose(got[:, j], expected, atol=1e-6)  # float32 squared distances
    assert ((got > 0) & (got < 1)).all()
    # the same number for a state alone as in any batch (views step 1 or K states at a time)
    for i in range(len(obs)):
        np.testing.assert_array_equal(scorer(obs[i : i + 1])[0], got[i])


def test_the_kernel_form_separates_its_floor_from_far_states_and_ends_as_the_rule_says():
    """On the peer's own states the kernel form sits at its floor (1 - the sample's mean
    self-similarity, not 0); far away it is 1. An r0 between the two ends a replaying learner at
    tS under the cumulative rule (its first margin, about -0.5, is past b = 0.1) and never ends a far one."""
    states = np.random.default_rng(1).normal(size=(80, OBS_DIM))
    peer = StateSample(states, np.arange(80))
    floor = StateScorer([peer], OBS_DIM, form="kernel")(states)[:, 0]
    assert 0.2 < floor.mean() < 0.6 and (floor < 0.9).all()
    far = states + 50.0
    np.testing.assert_allclose(StateScorer([peer], OBS_DIM, form="kernel")(far)[:, 0], 1.0)
    for trajectory, ends in ((states, True), (far, False)):
        spec = ConstraintSpec(threshold=0.9, start_step=20, metric="state-kernel")
        t, _, infos = _replay(trajectory, peer, spec)
        assert infos[LEARNER]["constraint_terminated"] == ends
        assert t == (20 if ends else 78)


def test_an_unknown_state_form_is_refused():
    assert STATE_FORMS == {"state": "nearest", "state-kernel": "kernel"}
    with pytest.raises(ValueError, match="unknown state-metric form 'median'"):
        StateScorer([_sample()], OBS_DIM, form="median")


@pytest.mark.parametrize("rule, fires_at", [("cumulative", 21), ("average", 21), ("instant", 21)])
def test_a_learner_replaying_a_peers_states_scores_zero_and_ends_as_the_rule_says(rule, fires_at):
    states = np.random.default_rng(1).normal(size=(80, OBS_DIM))
    peer = StateSample(states, np.arange(80))
    spec = ConstraintSpec(threshold=0.05, start_step=20, rule=rule, metric="state")

    def scores_zero(infos):
        assert infos["peer_0"]["distance"] == 0.0 and infos[LEARNER]["uniqueness"] == 0.0

    t, terms, infos = _replay(states, peer, spec, each_step=scores_zero)
    # cumulative: S_t = -(t - tS + 1) r0 <= -b first at t = 21; average/instant fire from t > tS = 20
    assert t == fires_at and infos[LEARNER]["constraint_terminated"] and terms[LEARNER]


def test_states_far_from_the_sample_never_end_the_episode():
    rng = np.random.default_rng(2)
    peer = StateSample(rng.normal(size=(80, OBS_DIM)), np.arange(80))
    far = rng.normal(size=(80, OBS_DIM)) + 50.0
    par = ipd_zoo.parallel_env(lambda: ReplayTask(far), [peer, peer],
                               constraint=ConstraintSpec(threshold=5.0, start_step=0, metric="state"))
    par.reset(seed=0)
    steps = 0
    while par.agents:
        _, _, _, truncs, infos = par.step({LEARNER: np.zeros(2, dtype=np.float32)})
        steps += 1
        assert infos["peer_1"]["distance"] > 5.0 and not infos[LEARNER]["constraint_terminated"]
    assert steps == 79 and truncs[LEARNER]


@pytest.mark.parametrize("metric", ["state", "state-kernel"])
def test_every_view_computes_the_same_state_distances(metric):
    states = np.random.default_rng(3).normal(size=(30, OBS_DIM))
    peers = [_sample(seed=0), _sample(seed=1, shift=1.0)]
    spec = ConstraintSpec(threshold=0.0, metric=metric)
    par = ipd_zoo.parallel_env(lambda: ReplayTask(states), peers, constraint=spec)
    aec = ipd_zoo.env(lambda: ReplayTask(states), peers, constraint=spec)
    vec = ipd_zoo.SocialInfluenceVectorEnv(gym.vector.SyncVectorEnv([lambda: ReplayTask(states)] * 2, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP), peers,
                                           constraint=spec)
    par.reset(seed=0)
    aec.reset(seed=0)
    vec.reset(seed=0)
    for t in range(5):
        _, _, _, _, infos = par.step({LEARNER: np.zeros(2, dtype=np.float32)})
        for _ in peers:
            aec.step(None)
        aec.step(np.zeros(2, dtype=np.float32))
        _, _, _, _, vinfos = vec.step(np.zeros((2, 2), dtype=np.float32), np.zeros((2, 2)))
        expected = StateScorer(peers, OBS_DIM, STATE_FORMS[metric])(states[t : t + 1])[0]
        np.testing.assert_array_equal([infos[f"peer_{j}"]["distance"] for j in range(2)], expected)
        np.testing.assert_array_equal(aec.infos[LEARNER]["uniqueness"], infos[LEARNER]["uniqueness"])
        np.testing.assert_array_equal(vinfos["peer_distance"][0], expected)


def test_the_state_metric_calls_no_peer_policy_and_asks_for_no_deterministic_action():
    calls = []

    class Peer:  # a policy that carries its states: only the states may be used
        states = _sample()

        def __call__(self, obs):
            calls.append(obs)
            return np.zeros((len(obs), 2))

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "compares the executed action" warning
        par = ipd_zoo.parallel_env(lambda: ReplayTask(np.zeros((10, OBS_DIM))), [Peer()],
                                   constraint=ConstraintSpec(metric="state"))
        _, reset_infos = par.reset(seed=0)
        _, _, _, _, infos = par.step({LEARNER: np.zeros(2, dtype=np.float32)})
    assert calls == []
    # no action was computed, so none is reported (not a NaN placeholder, which no two infos equal)
    assert set(reset_infos["peer_0"]) == set(infos["peer_0"]) == {"distance", "uniqueness", "vote"}


def test_no_view_reports_a_peer_action_under_the_state_metric():
    spec = ConstraintSpec(threshold=0.0, metric="state")
    task = lambda: ReplayTask(np.zeros((10, OBS_DIM)))  # noqa: E731
    single = ipd_zoo.parallel_env(task, [_sample()], constraint=spec, peers_as_agents=False)
    _, reset_infos = single.reset(seed=0)
    _, _, _, _, infos = single.step({LEARNER: np.zeros(2, dtype=np.float32)})
    for summary in (reset_infos[LEARNER]["peers"], infos[LEARNER]["peers"]):
        assert set(summary) == {"distance", "uniqueness", "vote"} and summary["distance"].shape == (1,)
    vec = ipd_zoo.SocialInfluenceVectorEnv(
        gym.vector.SyncVectorEnv([task] * 2, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP), [_sample()], constraint=spec)
    vec.reset(seed=0)
    _, _, _, _, vinfos = vec.step(np.zeros((2, 2), dtype=np.float32))
    assert "peer_action" not in vinfos and vinfos["peer_distance"].shape == (2, 1)


def dataclasses_replace(policy: FrozenMLP, states: StateSample) -> FrozenMLP:
    import dataclasses

    return dataclasses.replace(policy, states=states)


@pytest.mark.parametrize("metric", ["state", "state-kernel"])
def test_the_command_line_refuses_state_peers_without_samples(tmp_path, metric):
    source = Population(tmp_path / "peers", task="Hopper-v5", create=True)
    source.freeze(_mlp(11, 3), name="old_member")
    source.close()
    out = tmp_path / "run"
    done = subprocess.run(
        [PYTHON, "-m", "agents.apps.train", "--env", "Hopper-v5", "--method", "ipd", "--metric", metric,
         "--members", "1", "--timesteps", "2048", "--peers-from", str(tmp_path / "peers"), "--out", str(out)],
        capture_output=True, text=True, timeout=120,
    )
    assert_one_line_error(done, f"--metric {metric}", "'old_member'", "carries no state sample")
    assert not out.exists() or not any(out.iterdir())  # nothing written: the directory is reusable
    assert len(Population(tmp_path / "peers")) == 1


@pytest.mark.slow
def test_a_short_state_training_run_then_ipd_evaluate_against_a_reference(tmp_path):
    """End to end: members trained with --metric state carry their samples, the second one is
    measured against the first by the state metric, and ipd-evaluate --reference gives the envs'
    number (a member against its own population: its own sample is its nearest)."""
    out = tmp_path / "run"
    done = subprocess.run(
        [PYTHON, "-m", "agents.apps.train", "--out", str(out), "--metric", "state", "--threshold", "0.1",
         "--members", "2", "--timesteps", "256", "--num-envs", "2", "--num-steps", "128", "--eval-episodes", "1",
         "--no-progress", "--ppo", '{"num_minibatches": 2, "update_epochs": 1}'],
        capture_output=True, text=True, timeout=300,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    members = Population(out / "population").members()
    assert [m.policy.states is not None and len(m.policy.states.obs) > 0 for m in members] == [True, True]
    assert members[1].metadata["constraint_spec"]["metric"] == "state"
    assert 0 < members[1].metadata["uniqueness_to_peers"] < float("inf")
    report = tmp_path / "eval.json"
    done = subprocess.run(
        [PYTHON, "-m", "agents.apps.evaluate", str(out / "population"), "--reference", str(out / "population"),
         "--episodes", "1", "--json", str(report)],
        capture_output=True, text=True, timeout=300,
    )
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr[-2000:]
    rows = json.loads(report.read_text())["members"]
    for row in rows:  # the nearest reference member is the member itself: below its distance to the other
        assert 0 <= row["uniqueness_to_reference"] < row["uniqueness_min"]
