"""Tests for the population store (ipd_zoo/population.py)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch
import torch.nn as nn

from ipd_zoo.peers import FrozenMLP
from ipd_zoo.store.population import Member, Population, PopulationError

OBS, ACT = 5, 2
TASK = "Hopper-v4"


def make_mlp(seed: int, obs_dim: int = OBS, act_dim: int = ACT, hidden: int = 8) -> FrozenMLP:
    rng = np.random.default_rng(seed)
    return FrozenMLP(
        weights=(rng.normal(size=(obs_dim, hidden)), rng.normal(size=(hidden, act_dim))),
        biases=(rng.normal(size=hidden), rng.normal(size=act_dim)),
        activations=("tanh", "tanh"),
        obs_mean=rng.normal(size=obs_dim),
        obs_std=rng.uniform(0.5, 2.0, size=obs_dim),
        obs_clip=3.0,
        action_scale=np.array([1.0, 2.0])[:act_dim] if act_dim == 2 else None,
    )


def make_torch(seed: int) -> nn.Sequential:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(OBS, 8), nn.Tanh(), nn.Linear(8, ACT), nn.Tanh())


def obs_batch(seed: int = 0, n: int = 64) -> np.ndarray:
    return np.random.default_rng(seed).normal(scale=3.0, size=(n, OBS))


@pytest.fixture
def pop(tmp_path) -> Population:
    return Population(tmp_path / "pop", task=TASK, obs_dim=OBS, act_dim=ACT, create=True)


# ---------------------------------------------------------------------- round trip
def test_round_trip_frozen_and_torch(tmp_path):
    path = tmp_path / "pop"
    pop = Population(path, task=TASK, create=True)
    mlp = make_mlp(1)
    module = make_torch(2)
    mean, std = np.linspace(-1, 1, OBS), np.linspace(0.5, 2.0, OBS)
    m0 = pop.freeze(mlp, metadata={"seed": np.int64(3), "final_return": np.float32(1.5), "curve": np.arange(3)})
    m1 = pop.freeze(module, metadata={"final_return": float("nan"), "tag": ("a", "b")}, obs_mean=mean, obs_std=std, obs_clip=4.0)
    assert (m0.name, m0.index, m1.name, m1.index) == ("member_000", 0, "member_001", 1)
    assert (pop.obs_dim, pop.act_dim) == (OBS, ACT)  # fixed by the first member

    # on-disk layout
    manifest = json.loads((path / "manifest.json").read_text())
    assert manifest == {
        "format": "ipd-zoo-population",
        "version": 2,
        "task": TASK,
        "obs_dim": OBS,
        "act_dim": ACT,
        "members": [
            {"name": "member_000", "index": 0, "promoted": True},
            {"name": "member_001", "index": 1, "promoted": True},
        ],
    }
    record = json.loads((path / "members" / "member_001" / "member.json").read_text())
    assert record["architecture"]["activations"] == ["tanh", "tanh"]
    assert record["architecture"]["obs_clip"] == 4.0
    assert record["version"] == 2 and len(record["sha256"]) == 64 and len(record["weights_sha256"]) == 64

    again = Population(path, create=False)
    assert again.task == TASK and len(again) == 2
    obs = obs_batch()
    np.testing.assert_array_equal(again["member_000"].policy(obs), mlp(obs))
    np.testing.assert_array_equal(again["member_001"].policy(obs), m1.policy(obs))
    with torch.no_grad():
        z = np.clip((obs - mean) / std, -4.0, 4.0)
        expected = module(torch.as_tensor(z, dtype=torch.float32)).double().numpy()
    np.testing.assert_allclose(again["member_001"].policy(obs), expected, atol=1e-6)

    # numpy scalars/arrays become plain JSON, NaN becomes null, task is filled in
    assert again["member_000"].metadata == {"seed": 3, "final_return": 1.5, "curve": [0, 1, 2], "task": TASK}
    assert again["member_001"].metadata == {"final_return": None, "tag": ["a", "b"], "task": TASK}
    assert type(again["member_000"].metadata["seed"]) is int


def test_container_protocol(pop):
    for seed in range(3):
        pop.freeze(make_mlp(seed))
    assert len(pop) == 3
    assert [m.name for m in pop] == ["member_000", "member_001", "member_002"]
    assert "member_001" in pop and "member_009" not in pop and 1 not in pop
    assert pop[2].name == "member_002" and isinstance(pop[2], Member)
    with pytest.raises(KeyError, match="member_009"):
        pop["member_009"]
    with pytest.raises(IndexError):
        pop[7]
    # returned metadata is a copy
    pop["member_000"].metadata["task"] = "other"
    assert pop["member_000"].metadata["task"] == TASK


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_freeze_is_a_copy(pop, dtype):
    module = make_torch(0).to(dtype)
    mean, std = np.zeros(OBS), np.ones(OBS)
    member = pop.freeze(module, obs_mean=mean, obs_std=std)
    obs = obs_batch()
    before = member.policy(obs)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(1.0)
    mean += 10.0
    np.testing.assert_array_equal(pop["member_000"].policy(obs), before)

    w = np.random.default_rng(0).normal(size=(OBS, ACT))
    b = np.zeros(ACT)
    expected = obs @ w
    source = FrozenMLP((w,), (b,), ("identity",))
    frozen = pop.freeze(source)
    assert frozen.policy is not source
    w += 5.0
    b -= 5.0
    np.testing.assert_array_equal(frozen.policy(obs), expected)
    reopened = Population(pop.path)
    np.testing.assert_array_equal(reopened["member_000"].policy(obs), before)
    np.testing.assert_array_equal(reopened["member_001"].policy(obs), expected)


# ---------------------------------------------------------------------- peers
def test_peers_order_promote_demote(pop):
    mlps = [make_mlp(seed) for seed in range(4)]
    for i, mlp in enumerate(mlps):
        pop.freeze(mlp, promote=i != 1)
    obs = obs_batch()

    def peer_outputs(population):
        return [p(obs) for p in population.peers()]

    def expected(indices):
        return [mlps[i](obs) for i in indices]

    def same(a, b):
        return len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))

    assert same(peer_outputs(pop), expected([0, 2, 3]))
    pop.promote("member_001")
    pop.demote("member_002")
    pop.demote("member_002")  # idempotent
    assert same(peer_outputs(pop), expected([0, 1, 3]))
    assert [m.promoted for m in pop.members()] == [True, True, False, True]
    reopened = Population(pop.path, create=False)
    assert same(peer_outputs(reopened), expected([0, 1, 3]))
    with pytest.raises(KeyError):
        pop.promote("nobody")


def test_update_metadata(pop):
    pop.freeze(make_mlp(0), metadata={"seed": 1})
    pop.update_metadata("member_000", eval_return=np.float64(12.5), eval_episodes=np.int32(10), bad=float("inf"))
    assert pop["member_000"].metadata == {"seed": 1, "task": TASK, "eval_return": 12.5, "eval_episodes": 10, "bad": None}
    assert Population(pop.path)["member_000"].metadata == pop["member_000"].metadata
    with pytest.raises(PopulationError, match="member_000.*object"):
        pop.update_metadata("member_000", junk=object())
    with pytest.raises(PopulationError, match="task"):
        pop.update_metadata("member_000", task="Walker2d-v4")
    assert Population(pop.path)["member_000"].metadata["eval_return"] == 12.5  # store unchanged


def test_two_objects_share_the_store(pop):
    other = Population(pop.path)
    pop.freeze(make_mlp(0))
    member = other.freeze(make_mlp(1))  # mutations re-read the store first
    assert member.name == "member_001"
    assert [m.name for m in Population(pop.path)] == ["member_000", "member_001"]


# ---------------------------------------------------------------------- crash safety
def failing_replace(monkeypatch, target_name):
    real = os.replace

    def replace(src, dst):
        if os.path.basename(os.fspath(dst)) == target_name:
            raise OSError(f"simulated crash replacing {target_name}")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", replace)


@pytest.mark.parametrize("target", ["weights.npz", "member.json", "member_001", "manifest.json"])
def test_crash_during_freeze_keeps_old_members(pop, monkeypatch, target):
    first = make_mlp(0)
    pop.freeze(first)
    with monkeypatch.context() as m:
        failing_replace(m, target)
        with pytest.raises(OSError, match="simulated crash"):
            pop.freeze(make_mlp(1))
    obs = obs_batch()
    # a crash at the commit point leaves an unlisted member directory behind
    assert (pop.path / "members" / "member_001").exists() == (target == "manifest.json")
    assert [m.name for m in pop] == ["member_000"]  # the failed object is still consistent
    reopened = Population(pop.path, create=False)
    assert [m.name for m in reopened] == ["member_000"]
    np.testing.assert_array_equal(reopened["member_000"].policy(obs), first(obs))
    assert not [p for p in (pop.path / "members").iterdir() if p.name.startswith(".tmp-")]

    second = make_mlp(2)
    member = reopened.freeze(second)  # replaces an orphan member_001 dir if the crash left one
    assert member.name == "member_001"
    final = Population(pop.path, create=False)
    np.testing.assert_array_equal(final["member_001"].policy(obs), second(obs))
    assert len(final.peers()) == 2


def test_leftovers_are_ignored_by_readers_and_cleaned_by_the_writer(pop):
    pop.freeze(make_mlp(0))
    pop.close()  # no writer now: the leftovers below are a dead writer's
    (pop.path / "members" / ".tmp-member_001-dead").mkdir()
    (pop.path / "members" / ".tmp-member_001-dead" / "weights.npz").write_bytes(b"partial")
    (pop.path / ".tmp-manifest.json-dead").write_text("{")
    (pop.path / "members" / "member_007").mkdir()  # renamed into place but never committed
    reopened = Population(pop.path, create=False)
    assert [m.name for m in reopened] == ["member_000"]
    assert not reopened.writing
    assert (pop.path / ".tmp-manifest.json-dead").exists()  # a reader deletes nothing
    assert (pop.path / "members" / ".tmp-member_001-dead").exists()
    assert reopened.freeze(make_mlp(1)).name == "member_001"  # the first change takes the lock...
    assert reopened.writing
    assert not (pop.path / ".tmp-manifest.json-dead").exists()  # ...and cleans up
    assert not (pop.path / "members" / ".tmp-member_001-dead").exists()
    assert (pop.path / "members" / "member_007").exists()  # not a temporary: left alone


# ---------------------------------------------------------------------- corruption
def corrupt_flip(path):
    data = bytearray((path / "members" / "member_001" / "weights.npz").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (path / "members" / "member_001" / "weights.npz").write_bytes(bytes(data))


def corrupt_truncate(path):
    f = path / "members" / "member_001" / "weights.npz"
    f.write_bytes(f.read_bytes()[:100])


def corrupt_remove_weights(path):
    (path / "members" / "member_001" / "weights.npz").unlink()


def corrupt_member_json(path):
    (path / "members" / "member_001" / "member.json").write_text("{not json")


def corrupt_member_json_fields(path):
    (path / "members" / "member_001" / "member.json").write_text(json.dumps({"name": "member_001"}))


@pytest.mark.parametrize(
    "corrupt, file",
    [
        (corrupt_flip, "weights.npz"),
        (corrupt_truncate, "weights.npz"),
        (corrupt_remove_weights, "weights.npz"),
        (corrupt_member_json, "member.json"),
        (corrupt_member_json_fields, "member.json"),
    ],
)
def test_corrupt_member_is_detected(pop, corrupt, file):
    pop.freeze(make_mlp(0))
    pop.freeze(make_mlp(1))
    corrupt(pop.path)
    with pytest.raises(PopulationError, match=rf"member_001.*{file}") as info:
        Population(pop.path, create=False)
    assert "member_000" not in str(info.value)
    with pytest.raises(PopulationError, match="member_001"):
        pop.freeze(make_mlp(2))  # mutations re-read and verify the store too


def test_weights_swapped_between_members_is_detected(pop):
    pop.freeze(make_mlp(0))
    pop.freeze(make_mlp(1))
    members = pop.path / "members"
    (members / "member_001" / "weights.npz").write_bytes((members / "member_000" / "weights.npz").read_bytes())
    with pytest.raises(PopulationError, match="member_001.*weights.npz.*sha256"):
        Population(pop.path)


@pytest.mark.parametrize(
    "content",
    [
        "garbage{",
        "[]",
        json.dumps({"format": "something-else", "version": 1, "members": []}),
        json.dumps({"format": "ipd-zoo-population", "version": 3, "members": []}),
        json.dumps({"format": "ipd-zoo-population", "version": 2, "task": None, "obs_dim": 5, "act_dim": 2,
                    "members": [{"name": "../x", "index": 0, "promoted": True}]}),
    ],
)
def test_corrupt_manifest_is_detected(pop, content):
    pop.freeze(make_mlp(0))
    (pop.path / "manifest.json").write_text(content)
    with pytest.raises(PopulationError, match="manifest.json"):
        Population(pop.path)


def test_missing_manifest_with_members_is_not_recreated(pop):
    pop.freeze(make_mlp(0))
    (pop.path / "manifest.json").unlink()
    with pytest.raises(PopulationError, match="manifest.json.*member_000"):
        Population(pop.path)
    with pytest.raises(FileNotFoundError):
        Population(pop.path, create=False)


# ---------------------------------------------------------------------- mismatches
def test_open_with_mismatched_task_or_dims(pop):
    pop.freeze(make_mlp(0))
    with pytest.raises(PopulationError, match=r"Hopper-v4.*Walker2d-v4"):
        Population(pop.path, task="Walker2d-v4")
    with pytest.raises(PopulationError, match="obs_dim=5.*obs_dim=6"):
        Population(pop.path, obs_dim=6)
    with pytest.raises(PopulationError, match="act_dim=2.*act_dim=3"):
        Population(pop.path, act_dim=3)
    assert len(Population(pop.path, task=TASK, obs_dim=OBS, act_dim=ACT)) == 1


def test_freeze_mismatches(pop):
    pop.freeze(make_mlp(0))
    with pytest.raises(PopulationError, match="member_001.*obs_dim=7.*obs_dim=5"):
        pop.freeze(make_mlp(1, obs_dim=7))
    with pytest.raises(PopulationError, match="member_001.*act_dim=3.*act_dim=2"):
        pop.freeze(make_mlp(1, act_dim=3))
    with pytest.raises(PopulationError, match="member_001.*Ant-v4.*Hopper-v4"):
        pop.freeze(make_mlp(1), metadata={"task": "Ant-v4"})
    with pytest.raises(PopulationError, match="member_000.*already exists"):
        pop.freeze(make_mlp(1), name="member_000")
    with pytest.raises(PopulationError, match="not allowed"):
        pop.freeze(make_mlp(1), name="../escape")
    with pytest.raises(PopulationError, match="member_001.*metadata.*set"):
        pop.freeze(make_mlp(1), metadata={"x": {1, 2}})
    with pytest.raises(TypeError):
        pop.freeze(lambda obs: obs)
    with pytest.raises(TypeError):
        pop.freeze(make_mlp(1), obs_clip=5.0)
    assert [m.name for m in Population(pop.path)] == ["member_000"]  # nothing was written
    assert [p.name for p in (pop.path / "members").iterdir()] == ["member_000"]
    assert pop.freeze(make_mlp(1), name="custom").index == 1


def test_task_fixed_by_first_member(tmp_path):
    pop = Population(tmp_path / "p", create=True)
    assert (pop.task, pop.obs_dim, pop.act_dim) == (None, None, None)
    pop.freeze(make_mlp(0), metadata={"task": "Ant-v4"})
    reopened = Population(tmp_path / "p")
    assert (reopened.task, reopened.obs_dim, reopened.act_dim) == ("Ant-v4", OBS, ACT)
    with pytest.raises(PopulationError, match="Ant-v4"):
        reopened.freeze(make_mlp(1), metadata={"task": "Hopper-v4"})


def test_create_false_on_missing_path(tmp_path):
    with pytest.raises(FileNotFoundError):
        Population(tmp_path / "missing", create=False)
    assert not (tmp_path / "missing").exists()


def test_refuses_foreign_directory(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(PopulationError, match="not a population store"):
        Population(tmp_path, create=True)
