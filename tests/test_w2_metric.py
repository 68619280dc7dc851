"""``metric="w2"``: Wasserstein-2 between the Gaussian policies (issue 17, item 3).

W2 between diagonal Gaussians is ``sqrt(||mu1 - mu2||^2 + ||sigma1 - sigma2||^2)``: numbers
worked by hand here, the same number in every view, in evaluation, and from members whose std
the store keeps; the learner's ``[mean, std]`` arrives through the deterministic-action channel
and every malformed one is refused in one line naming the learner.
"""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from ipd_zoo import (
    LEARNER,
    ConstraintSpec,
    FrozenMLP,
    Population,
    PopulationError,
    SocialInfluenceVectorEnv,
    action_distance,
    env,
    learner_env,
    make_vector_task,
    parallel_env,
    uniqueness_matrix,
)
from ipd_zoo.envs.pipeline import uniqueness_to_peers

ROOT = Path(__file__).resolve().parents[1]
W2 = ConstraintSpec(threshold=0.5, metric="w2", start_step=0)


class GaussianPeer:
    """A callable peer with a constant mean and a state-independent ``action_std``."""

    def __init__(self, mean, std):
        self.mean = np.asarray(mean, dtype=np.float64)
        self.action_std = np.asarray(std, dtype=np.float64)

    def __call__(self, obs):
        return np.tile(self.mean, (np.asarray(obs).shape[0], 1))


# ---------------------------------------------------------------------- the number
@pytest.mark.parametrize(
    "mean_a, std_a, mean_b, std_b, expected",
    [
        # means 3 apart, stds 4 apart in one dimension: sqrt(3^2 + 4^2) = 5
        ([0.0, 0.0], [1.0, 1.0], [3.0, 0.0], [1.0, 5.0], 5.0),
        # equal Gaussians: 0
        ([0.2, -0.7], [0.5, 0.3], [0.2, -0.7], [0.5, 0.3], 0.0),
        # the std alone changes: |1 - 3| = 2, though the means (what l2 sees) are equal
        ([0.4, 0.4], [1.0, 1.0], [0.4, 0.4], [1.0, 3.0], 2.0),
        # 3-D: means 1 apart in each dimension, stds 1 apart in two: sqrt(3 + 2)
        ([0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0], math.sqrt(5.0)),
    ],
)
def test_w2_against_hand_computation(mean_a, std_a, mean_b, std_b, expected):
    a, b = np.r_[mean_a, std_a], np.r_[mean_b, std_b]
    assert action_distance(a, b, "w2") == pytest.approx(expected, abs=1e-15)
    # the pipeline computes the same number, from a peer with that std and the learner's [mean, std]
    par = parallel_env(_tiny(len(mean_a)), [GaussianPeer(mean_b, std_b)], constraint=W2.replace(threshold=0.0),
                       learner_policy=lambda obs: a)
    par.reset(seed=0)
    infos = par.step({LEARNER: np.zeros(len(mean_a))})[4]
    assert infos["peer_0"]["distance"] == pytest.approx(expected, abs=1e-15)
    assert action_distance(np.r_[mean_a, std_a], np.r_[mean_a, std_a], "w2") == 0.0


def _tiny(act_dim):
    from conftest import _tiny_factory

    return _tiny_factory(act_dim)


def test_every_view_and_evaluation_compute_the_same_w2():
    peers = [GaussianPeer([3.0, 0.0], [1.0, 5.0]), GaussianPeer([0.0, 0.0], [1.0, 1.5])]
    mine = np.array([0.0, 0.0, 1.0, 1.0])
    expected = [5.0, 0.5]
    spec = W2.replace(threshold=0.0)

    par = parallel_env(_tiny(2), peers, constraint=spec)
    par.reset(seed=0)
    infos = par.step({LEARNER: np.zeros(2)}, deterministic_action=mine)[4]
    assert [infos[f"peer_{j}"]["distance"] for j in range(2)] == pytest.approx(expected)

    aec = env(_tiny(2), peers, constraint=spec, peers_as_agents=False)
    aec.reset(seed=0)
    aec.unwrapped.set_deterministic_action(mine)
    aec.step(np.zeros(2))
    assert list(aec.infos[LEARNER]["peers"]["distance"]) == pytest.approx(expected)

    single = learner_env(_tiny(2), peers, constraint=spec, learner_policy=lambda obs: mine)
    single.reset(seed=0)
    assert list(single.step(np.zeros(2))[4]["peers"]["distance"]) == pytest.approx(expected)

    paired = parallel_env(_tiny(2), peers, constraint=spec, paired_action=True)
    assert paired.action_space(LEARNER).shape == (6,)
    paired.reset(seed=0)
    infos = paired.step({LEARNER: np.r_[np.zeros(2), mine]})[4]
    assert [infos[f"peer_{j}"]["distance"] for j in range(2)] == pytest.approx(expected)

    for vectorization in ("sync", "split"):
        vec = SocialInfluenceVectorEnv(make_vector_task(_tiny(2), 2, vectorization=vectorization), peers, constraint=spec)
        assert vec.compares_gaussian
        vec.reset(seed=0)
        vec.set_deterministic_actions(np.tile(mine, (2, 1)))
        infos = vec.step(np.zeros((2, 2)))[4]
        np.testing.assert_allclose(infos["peer_distance"], [expected, expected])
        vec.close()

    # evaluation: a policy with an action_std, measured as the envs measure it and as the report does
    policy = GaussianPeer([0.0, 0.0], [1.0, 1.0])
    states = np.zeros((4, 2))
    assert uniqueness_to_peers(policy, peers, states, spec) == pytest.approx(0.5)
    matrix = uniqueness_matrix([policy, *peers], states, "w2")
    assert matrix[0, 1:] == pytest.approx(expected)


def test_the_constraint_ends_an_episode_on_a_std_change_alone_never_on_it_under_l2():
    """The means agree, so l2 measures 0 and ends the episode; w2 sees the stds 2 apart."""
    peers = [GaussianPeer([0.0, 0.0], [1.0, 3.0])]
    mine = np.array([0.0, 0.0, 1.0, 1.0])
    for metric, distance in (("w2", 2.0), ("l2", 0.0)):
        spec = ConstraintSpec(threshold=1.0, metric=metric, start_step=0, rule="instant")
        par = parallel_env(_tiny(2), peers, constraint=spec,
                           learner_policy=(lambda obs: mine) if metric == "w2" else (lambda obs: mine[:2]))
        par.reset(seed=0)
        for _ in range(2):  # the instant rule applies from t > tS = 0
            _, _, terms, _, infos = par.step({LEARNER: np.zeros(2)})
            assert infos["peer_0"]["distance"] == distance
        assert infos[LEARNER]["constraint_terminated"] is (metric == "l2")
        assert terms[LEARNER] is (metric == "l2")


# ---------------------------------------------------------------------- peers' std
@pytest.mark.parametrize(
    "std, message",
    [
        ([1.0, -0.5], "action_std must be strictly positive"),
        ([1.0, 0.0], "action_std must be strictly positive"),
        ([1.0, np.nan], "action_std contains NaN or infinite values"),
        ([1.0, 1.0, 1.0], "action_std has 3 entries, expected 2"),
    ],
)
def test_frozen_mlp_validates_its_std(std, message):
    with pytest.raises(ValueError, match=message):
        FrozenMLP([np.ones((3, 2))], [np.zeros(2)], ["tanh"], action_std=std)


def test_a_peer_without_std_is_one_error_naming_it():
    peers = [GaussianPeer([0.0, 0.0], [1.0, 1.0]), lambda obs: np.zeros((len(obs), 2))]
    with pytest.raises(ValueError, match=r"^peer_1 has no action std, which a metric comparing Gaussian") as info:
        parallel_env(_tiny(2), peers, constraint=W2)
    assert "\n" not in str(info.value)
    bad = GaussianPeer([0.0, 0.0], [1.0, -1.0])
    with pytest.raises(ValueError, match=r"^peer_0's action_std must be finite and > 0"):
        parallel_env(_tiny(2), [bad], constraint=W2)
    # under l2 the std plays no part: the same peers are fine
    parallel_env(_tiny(2), peers, constraint=W2.replace(metric="l2"), learner_policy="executed").close()


def test_the_store_round_trips_the_std_under_its_checksum(tmp_path, make_mlp):
    store = Population(tmp_path / "pop", task="Tiny", create=True)
    base = make_mlp(0, 2, 2)
    with_std = FrozenMLP(base.weights, base.biases, base.activations, base.obs_mean, base.obs_std, base.obs_clip,
                         action_std=[0.3, 0.7])
    store.freeze(with_std, name="gaussian")
    store.freeze(base, name="old")  # frozen without a std, as every member before w2
    store.close()
    again = Population(tmp_path / "pop", create=False)
    members = {m.name: m for m in again.members()}
    np.testing.assert_array_equal(members["gaussian"].policy.action_std, [0.3, 0.7])
    assert members["old"].policy.action_std is None  # a store without it still loads
    with pytest.raises(ValueError, match=r"^peer_1 has no action std"):
        parallel_env(_tiny(2), list(again.peers()), constraint=W2)

    # the std is in weights.npz, which the checksum covers: an edited std is refused
    weights = tmp_path / "pop" / "members" / "gaussian" / "weights.npz"
    with np.load(weights, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    assert "action_std" in arrays
    arrays["action_std"] = np.array([0.3, 0.8])
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    weights.write_bytes(buffer.getvalue())
    with pytest.raises(PopulationError, match=r"gaussian.*weights.npz is corrupt"):
        Population(tmp_path / "pop", create=False).members()


# ---------------------------------------------------------------------- the learner's [mean, std]
GOOD = np.array([0.0, 0.0, 1.0, 1.0])
BAD = {
    "wrong-shape": (np.zeros(2), r"has shape \(2,\), expected \(4,\)"),
    "nan": (np.array([0.0, 0.0, np.nan, 1.0]), "contains NaN or infinite values"),
    "zero-std": (np.array([0.0, 0.0, 1.0, 0.0]), r"the std \(the second half\) must be > 0"),
    "negative-std": (np.array([0.0, 0.0, -1.0, 1.0]), r"the std \(the second half\) must be > 0"),
}


def _step_with(channel, value):
    peers = [GaussianPeer([1.0, 1.0], [1.0, 1.0])]
    if channel == "vector":
        vec = SocialInfluenceVectorEnv(make_vector_task(_tiny(2), 2), peers, constraint=W2)
        vec.reset(seed=0)
        vec.set_deterministic_actions(np.tile(value, (2, 1)) if value.shape == (4,) else np.tile(value, (2, 1)))
        return vec.step(np.zeros((2, 2)))
    if channel == "paired":
        par = parallel_env(_tiny(2), peers, constraint=W2, paired_action=True)
        par.reset(seed=0)
        return par.step({LEARNER: np.r_[np.zeros(2), value]})
    par = parallel_env(_tiny(2), peers, constraint=W2,
                       learner_policy=(lambda obs: value) if channel == "learner_policy" else None)
    par.reset(seed=0)
    if channel == "deterministic_action":
        return par.step({LEARNER: np.zeros(2)}, deterministic_action=value)
    if channel == "set_deterministic_action":
        par.set_deterministic_action(value)
    return par.step({LEARNER: np.zeros(2)})


CHANNELS = ("deterministic_action", "set_deterministic_action", "learner_policy", "paired", "vector")


@pytest.mark.parametrize("bad", list(BAD))
@pytest.mark.parametrize("channel", CHANNELS)
def test_the_learner_std_channel_refuses_bad_input_in_one_line(channel, bad):
    value, message = BAD[bad]
    if channel == "vector" and bad == "wrong-shape":
        message = r"has shape \(2, 2\), expected \(2, 4\)"
    if channel == "paired" and bad == "wrong-shape":
        message = r"learner's action has shape \(4,\), expected \(6,\)"
    with pytest.raises(ValueError, match=message) as info:
        _step_with(channel, value)
    text = str(info.value)
    assert "\n" not in text and "learner" in text, text
    _step_with(channel, GOOD)  # the same channel takes a good one


def test_w2_without_the_learner_std_is_refused():
    peers = [GaussianPeer([1.0, 1.0], [1.0, 1.0])]
    with pytest.raises(ValueError, match=r"compares the learner's Gaussian policy, but learner_policy='executed'"):
        parallel_env(_tiny(2), peers, constraint=W2, learner_policy="executed")
    par = parallel_env(_tiny(2), peers, constraint=W2)
    par.reset(seed=0)
    with pytest.raises(ValueError, match=r"but only the executed action was given: pass its \[mean, std\]"):
        par.step({LEARNER: np.zeros(2)})
    assert par.agents  # the refused step left the episode as it was
    par.step({LEARNER: np.zeros(2)}, deterministic_action=GOOD)


# ---------------------------------------------------------------------- the command line
@pytest.mark.slow
def test_a_short_w2_training_run_freezes_members_with_their_std(tmp_path):
    out = tmp_path / "run"
    args = [sys.executable, str(ROOT / "scripts" / "train_population.py"), "--out", str(out), "--metric", "w2",
            "--threshold", "0.1", "--members", "2", "--timesteps", "256", "--num-envs", "2", "--num-steps", "128",
            "--eval-episodes", "1", "--no-progress", "--ppo", '{"num_minibatches": 2, "update_epochs": 1}']
    done = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    store = Population(out / "population", create=False)
    members = store.members()
    assert len(members) == 2
    for member in members:
        std = member.policy.action_std
        assert std is not None and std.shape == (3,) and (std > 0).all()
        assert member.metadata["constraint_spec"]["metric"] == "w2"
    # the second member trained against the first: its uniqueness is measured by W2
    assert members[1].metadata["uniqueness_to_peers"] > 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["metric"] == "w2"


def test_reproduce_passes_the_metric_to_every_population_with_peers(tmp_path):
    from agents.reproduction.grid import GridError, resolve_grid

    grid = resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=2048, metric="w2", thresholds=[0.5, 1.0])
    assert grid.to_dict()["metric"] == "w2"
    for name, _, _ in grid.sweep_cells():
        assert grid.population_config("Hopper-v5", "ipd", tmp_path, name).metric == "w2"
    assert grid.population_config("Hopper-v5", "ppo", tmp_path).metric == "l2"  # PPO compares nothing
    assert "metric" not in resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=2048).to_dict()  # old grids read the same
    with pytest.raises(GridError, match=r"--metric: unknown metric 'w3'"):
        resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=2048, metric="w3")


def test_reproduce_refuses_an_unknown_metric_in_one_line(tmp_path):
    done = subprocess.run([sys.executable, "-m", "agents.apps.reproduce", "--tasks", "Hopper-v5", "--methods", "ipd",
                           "--metric", "tv", "--out", str(tmp_path / "grid")],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "--metric: metric 'tv' compares action probabilities" in lines[0], done.stderr
    assert not (tmp_path / "grid").exists()


def test_the_report_gives_each_population_its_metric():
    from agents.reporting.table1 import CSV_FIELDS, TableRow, table_csv, table_markdown

    def row(method, metric):
        return TableRow("Hopper-v5", method, 2, 2048, 0.5, None, 1.0, 0.0, None, None, None, None, None, metric=metric)

    plain = table_markdown([row("ppo", None), row("ipd", "l2")])
    assert "Metric" not in plain[0]  # an l2 grid's table is as before
    lines = table_markdown([row("ppo", None), row("ipd", "w2")])
    assert "| Metric |" in lines[0] and "| — |" in lines[2] and "| w2 |" in lines[3]
    csv_text = table_csv([row("ipd", "w2")]).decode().splitlines()
    assert csv_text[0].split(",")[-1] == "metric" == CSV_FIELDS[-1] and csv_text[1].endswith(",w2")
