"""Each member records what it trained against (``trained_against``: seeded peers included, with
their weights' sha256) and the versions that trained it; the report's motion strip and
``ipd-watch`` read that record back instead of re-deriving the peers."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.reporting import rendering, report
from agents.runs.grid_results import load_grid
from ipd_zoo import FrozenMLP, Population
from ipd_zoo.versions import installed_versions

from cli_helpers import assert_one_line_error
from helpers import needs_gl

ROOT = Path(__file__).resolve().parents[1]
TASK = "Hopper-v5"
TINY = ["--timesteps", "768", "--num-envs", "2", "--num-steps", "128", "--eval-episodes", "1", "--members", "2",
        "--ppo", '{"num_minibatches":2,"update_epochs":2}', "--no-progress"]
RECORDED = ("mujoco", "gymnasium", "numpy", "torch")


def _train(out: Path, method: str, *extra: str) -> None:
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "train_population.py"), "--env", TASK,
                           "--method", method, "--out", str(out), *TINY, *extra],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]




@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    """``grid/Hopper-v5/ppo`` and ``grid/Hopper-v5/ipd``, the IPD run seeded with the PPO members."""
    root = tmp_path_factory.mktemp("trained_against") / "grid"
    _train(root / TASK / "ppo", "ppo")
    _train(root / TASK / "ipd", "ipd", "--peers-from", str(root / TASK / "ppo" / "population"))
    return root


def _record(store: Path, name: str) -> dict:
    return json.loads((store / "members" / name / "member.json").read_text())["metadata"]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _weights(policy: FrozenMLP) -> bytes:
    return b"".join(np.ascontiguousarray(a).tobytes() for a in policy.to_arrays().values())


@pytest.mark.slow  # two tiny training runs (~20 s), shared by the tests below
def test_members_record_the_seeded_and_earlier_peers_with_matching_hashes(grid):
    seeded = grid / TASK / "ppo" / "population"
    own = grid / TASK / "ipd" / "population"
    first, second = _record(own, "member_000"), _record(own, "member_001")
    expected = [{"name": n, "store": str(seeded), "weights_sha256": _sha256(seeded / "members" / n / "weights.npz")}
                for n in ("member_000", "member_001")]
    assert first["trained_against"] == expected
    assert second["trained_against"] == expected + [
        {"name": "member_000", "store": str(own), "weights_sha256": _sha256(own / "members" / "member_000" / "weights.npz")}
    ]
    assert second["num_peers"] == 3
    # the full constraint, the method's settings and what computed them
    assert second["constraint_spec"]["rule"] == "cumulative" and second["constraint_spec"]["threshold"] > 0
    assert isinstance(second["method_settings"], dict)
    for name in RECORDED:
        assert second["versions"][name] == installed_versions()[name]
    # a method without peers records that it had none
    assert _record(seeded, "member_001")["trained_against"] == []


@pytest.mark.slow
def test_summary_records_the_versions(grid):
    summary = json.loads((grid / TASK / "ppo" / "summary.json").read_text())
    assert {k: summary["versions"][k] for k in RECORDED} == {k: installed_versions()[k] for k in RECORDED}
    assert all(summary["versions"][k] for k in RECORDED)
    assert summary["versions"]["cpu"] and summary["versions"]["torch_cpu_capability"]  # the kernels it ran


@pytest.mark.slow
def test_the_same_seed_gives_the_same_metrics(grid, tmp_path):
    again = tmp_path / "ppo_again"
    _train(again, "ppo")
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "compare_metrics.py"),
                           str(grid / TASK / "ppo" / "metrics.csv"), str(again / "metrics.csv")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr


@pytest.mark.slow
@needs_gl
def test_the_report_strip_measures_each_member_against_its_recorded_peers(grid, tmp_path, monkeypatch):
    seen: dict[str, list[bytes]] = {}
    original = rendering.record_episode

    def spy(policy, task, **kwargs):
        seen[_weights(policy)] = [_weights(p) for p in kwargs["peers"]]
        return original(policy, task, **kwargs)

    monkeypatch.setattr(rendering, "record_episode", spy)
    pop = load_grid(grid).populations[TASK]["ipd"]
    lines: list[str] = []
    settings = report.RenderSettings(snapshots=2, width=64, height=48, max_steps=4, strip_every=2)
    report._strip(pop, tmp_path, settings, lines.append)
    seeded = [m.policy for m in Population(grid / TASK / "ppo" / "population")]
    own = [m.policy for m in Population(grid / TASK / "ipd" / "population")]
    assert seen[_weights(own[0])] == [_weights(p) for p in seeded]
    assert seen[_weights(own[1])] == [_weights(p) for p in seeded + own[:1]]
    assert not any("trained_against" in line for line in lines)


def _watch(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "watch.py"), *args, "--max-steps", "4",
                           "--width", "64", "--height", "48", "--snapshots", "2"],
                          capture_output=True, text=True, timeout=300, env={**os.environ})


@pytest.mark.slow
@needs_gl
def test_watch_defaults_to_the_recorded_peers(grid, tmp_path):
    done = _watch(str(grid / TASK / "ipd" / "population"), "--out", str(tmp_path / "watch"))
    assert done.returncode == 0, done.stderr
    lines = {line.split(":")[0]: line for line in done.stdout.splitlines() if line.startswith("member_")}
    assert "2 peers)" in lines["member_000"] and "3 peers)" in lines["member_001"]


@pytest.mark.slow
@needs_gl
def test_a_recorded_peer_that_changed_is_one_line(grid, tmp_path):
    copy = tmp_path / "grid"
    shutil.copytree(grid, copy)
    seeded = grid / TASK / "ppo" / "population"  # the record names the original path: replace what is there
    backup = tmp_path / "ppo_backup"
    shutil.move(str(seeded), backup)
    try:
        other = Population(seeded, task=TASK, create=True)
        for _ in range(2):
            other.freeze(FrozenMLP((np.zeros((11, 3)),), (np.zeros(3),), ("tanh",)))
        other.close()
        done = _watch(str(copy / TASK / "ipd" / "population"), "--member", "0", "--out", str(tmp_path / "w"))
        assert_one_line_error(done, "member_000", "trained against member_000 of", "weights have changed")
    finally:
        shutil.rmtree(seeded)
        shutil.move(str(backup), seeded)


@pytest.mark.slow
@needs_gl
def test_the_report_strip_of_older_members_falls_back_and_says_so(grid, tmp_path, monkeypatch):
    copy = tmp_path / "grid"
    shutil.copytree(grid / TASK / "ipd", copy / TASK / "ipd", ignore=shutil.ignore_patterns("checkpoints", "tensorboard"))
    for folder in (copy / TASK / "ipd" / "population" / "members").iterdir():  # as an older version froze them
        record = json.loads((folder / "member.json").read_text())
        del record["metadata"]["trained_against"]  # the metadata is outside the checksum
        (folder / "member.json").write_text(json.dumps(record))
    seen: list[int] = []
    original = rendering.record_episode

    def spy(policy, task, **kwargs):
        seen.append(len(kwargs["peers"]))
        return original(policy, task, **kwargs)

    monkeypatch.setattr(rendering, "record_episode", spy)
    lines: list[str] = []
    settings = report.RenderSettings(snapshots=2, width=64, height=48, max_steps=4, strip_every=2)
    report._strip(load_grid(copy).populations[TASK]["ipd"], tmp_path, settings, lines.append)
    assert seen == [0, 1]  # the earlier members of the store only: the seeded peers are not known
    assert f"{TASK}/ipd: member_000, member_001 record no trained_against (frozen by an older version): " \
           "measured against the earlier members of their store" in lines


@pytest.mark.slow
def test_an_archived_grid_finds_its_seeded_peers_in_the_archives_beside_it(grid, tmp_path, monkeypatch):
    """Archived by scripts/archive_grid.py and moved to a machine without the run's paths, a member's
    seeded peers resolve from the archive beside it, or else from one a folder further out, by name
    and weights hash, nearest first; outside an archive the missing path is still a one-line error,
    and a store beside it with other weights is no match."""
    from agents.runs import member_record
    from agents.runs.member_record import PeerRecordError, recorded_peers

    collection = tmp_path / "collection"  # hidden and loose copies stay outside it
    archives = collection / "archives"
    for name in ("ipd-run", "ppo-run"):
        done = subprocess.run([sys.executable, str(ROOT / "scripts" / "archive_grid.py"), str(grid),
                               str(archives / name)], capture_output=True, text=True, timeout=600, cwd=ROOT)
        assert done.returncode == 0, done.stderr[-2000:]
    seeded = grid / TASK / "ppo" / "population"
    hidden = tmp_path / "hidden"
    shutil.move(str(seeded), hidden)  # the recorded path is gone, as on a fresh clone
    searched: list[Path] = []
    index_under = member_record._index_under
    monkeypatch.setattr(member_record, "_index_under", lambda folder: searched.append(folder) or index_under(folder))
    try:
        shutil.rmtree(archives / "ipd-run" / TASK / "ppo")  # only the other archive holds the seeded peers
        store = Population(archives / "ipd-run" / TASK / "ipd" / "population")
        first = sorted(store.members(), key=lambda m: m.index)[0]
        peers = recorded_peers(first, store)
        ppo = Population(archives / "ppo-run" / TASK / "ppo" / "population")
        assert [_weights(p) for p in peers] == [_weights(m.policy) for m in sorted(ppo.members(), key=lambda m: m.index)]
        assert searched == [archives]  # found beside it: the folder above is never read
        loose = tmp_path / "loose"
        shutil.copytree(archives / "ipd-run" / TASK / "ipd" / "population", loose)
        with pytest.raises(PeerRecordError, match="cannot be read"):
            recorded_peers(first, Population(loose))
        # A peer archive one folder further out (another grid of the collection) is found too, once
        # the archives beside it have been searched.
        shutil.move(str(archives / "ppo-run"), collection / "ppo-elsewhere")
        searched.clear()
        assert [_weights(p) for p in recorded_peers(first, store)] == [_weights(p) for p in peers]
        assert searched == [archives, collection]
        # Two copies of a peer with the same weights but another architecture: ambiguous, refused.
        shutil.copytree(collection / "ppo-elsewhere", collection / "ppo-altered")
        altered = collection / "ppo-altered" / TASK / "ppo" / "population" / "members" / "member_000" / "member.json"
        record = json.loads(altered.read_text())
        record["architecture"]["activations"] = ["relu"] * len(record["architecture"]["activations"])
        altered.write_text(json.dumps(record))
        with pytest.raises(PeerRecordError, match="member_000 with those weights in different forms"):
            recorded_peers(first, store)
        shutil.rmtree(collection / "ppo-altered")
        shutil.rmtree(collection / "ppo-elsewhere")
        other = Population(archives / "other" / "population", task=TASK, create=True)
        for _ in range(2):
            other.freeze(FrozenMLP((np.zeros((11, 3)),), (np.zeros(3),), ("tanh",)))
        other.close()
        with pytest.raises(PeerRecordError, match=f"no store under {archives} or {collection} holds member_000"):
            recorded_peers(first, store)
    finally:
        shutil.move(str(hidden), seeded)


def test_the_search_for_an_archives_peers_never_climbs_to_the_filesystem_root_or_the_home_folder():
    from agents.runs.member_record import _search_folders

    assert _search_folders(Path("/data/repro/budget/cell")) == (Path("/data/repro/budget"), Path("/data/repro"))
    assert _search_folders(Path("/data/cell")) == (Path("/data"),)  # the folder above is /
    assert _search_folders(Path("/cell")) == (Path("/"),)
    assert _search_folders(Path.home() / "archives" / "cell") == (Path.home() / "archives",)
