"""Smoke tests: every command-line program runs on a tiny budget and says what it should."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from agents.training import train_population
from helpers import small_population_config

ROOT = Path(__file__).resolve().parents[1]


def _script(name: str, *args: str, timeout: int = 300) -> subprocess.CompletedProcess:
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / name), *args], capture_output=True, text=True, timeout=timeout
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "tiny"
    cfg = small_population_config(out, timesteps=512, num_envs=2, ppo={"num_minibatches": 2, "update_epochs": 1})
    train_population(cfg, log=lambda s: None)
    return out


@pytest.mark.slow
def test_evaluate_population_against_a_reference(tiny_run, tmp_path):
    out = tmp_path / "eval.json"
    done = _script(
        "evaluate_population.py",
        str(tiny_run / "population"),
        "--reference",
        str(tiny_run / "population"),
        "--episodes",
        "2",
        "--json",
        str(out),
    )
    assert "Hopper-v5: 2 members" in done.stdout
    figures = json.loads(out.read_text())
    assert [m["name"] for m in figures["members"]] == ["member_000", "member_001"]
    # Against itself the nearest reference member is the member itself: distance 0.
    assert all(m["uniqueness_to_reference"] == 0.0 for m in figures["members"])
    assert all(m["uniqueness_min"] > 0.0 for m in figures["members"])


@pytest.mark.slow
def test_plot_and_summarise(tiny_run, tmp_path):
    png = tmp_path / "plot.png"
    _script("plot_population.py", str(tiny_run), "--out", str(png))
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    table = _script("summarise_runs.py", str(tiny_run)).stdout
    assert "| tiny | Hopper-v5 | ipd | 512 |" in table


@pytest.mark.slow
def test_bench_env_prints_every_variant():
    done = _script("bench_env.py", "--steps", "30", "--rounds", "1", "--state-sizes", "5000", "100")
    for task in ("Hopper-v5", "HalfCheetah-v5"):
        for variant in ("plain gymnasium", "0 peers", "1 peers", "3 peers", "9 peers",
                        "9 state peers of 5000 states", "9 state peers of 100 states", "8 copies, 9 state peers"):
            assert any(task in line and variant in line for line in done.stdout.splitlines()), (task, variant)


@pytest.mark.slow
def test_ab_env_step_finds_a_tree_identical_to_itself():
    # The A/A comparison: the working tree as its own "old" tree; every view and setting (the state
    # metric's too) is compared bit for bit before the (tiny) timing.
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "ab_env_step.py"), "--old-tree", str(ROOT),
                           "--steps", "20", "--rounds", "1", "--check-steps", "30"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    for task in ("Hopper-v5", "HalfCheetah-v5"):
        assert f"# {task}: old and new outputs identical bit for bit over 450 steps (5 settings x 3 views)" in done.stdout
        for variant in ("ParallelEnv, no peers", "ParallelEnv, 9 peers", "ParallelEnv, 9 state peers",
                        "vector env, 8 copies, 9 peers"):
            assert f"| {task} | {variant} |" in done.stdout, (task, variant)


@pytest.mark.slow
def test_bench_train_runs_side_by_side():
    pytest.importorskip("stable_baselines3")
    done = _script("bench_train.py", "--steps", "2048", "--rounds", "1", timeout=600)
    assert "speed-up over SB3" in done.stdout and "cost of 9 action peers" in done.stdout
    assert "cost of 9 state peers over plain PPO (sync" in done.stdout
    shares = done.stdout.split("update's share of ours' loop time (median over rounds; the rest is sampling): ")[1]
    shares = dict(part.split() for part in shares.splitlines()[0].split(", "))
    assert {"sync", "sync_ipd", "split"} <= set(shares) and "sb3" not in shares
    assert all(0 < float(v.rstrip("%")) < 100 for v in shares.values()), shares


@pytest.mark.slow
def test_bench_train_times_whole_processes():
    pytest.importorskip("stable_baselines3")
    done = _script("bench_train.py", "--whole-process", "--steps", "4096", "--sb3-steps", "2048", "--rounds", "1",
                   timeout=600)
    assert "| `train_population.py --method ppo --members 1 --timesteps 4096` |" in done.stdout
    assert "per-round ratios:" in done.stdout


@pytest.mark.slow
def test_examples_run():
    external = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "external_peers.py")], capture_output=True, text=True, timeout=300
    )
    assert external.returncode == 0, external.stderr[-3000:]
    assert "episode of" in external.stdout and "U =" in external.stdout
    pytest.importorskip("stable_baselines3")
    sb3 = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "sb3_learner.py"), "--timesteps", "2048"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert sb3.returncode == 0, sb3.stderr[-3000:]
    assert "ended by the uniqueness constraint" in sb3.stdout


def test_compare_metrics_names_the_first_difference(tiny_run, tmp_path):
    same = _script("compare_metrics.py", str(tiny_run), str(tiny_run))
    assert "identical apart from timing columns" in same.stdout
    rows = (tiny_run / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    changed = rows[1].split(",")
    changed[header.index("sps")] = "1"  # timing: ignored
    changed[header.index("value_loss")] = "123"
    edited = tmp_path / "metrics.csv"
    edited.write_text("\n".join([rows[0], ",".join(changed), *rows[2:]]) + "\n")
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "compare_metrics.py"), str(tiny_run / "metrics.csv"), str(edited)],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 1
    assert "row 1 (member 0, iteration 1), column value_loss" in done.stdout and "'123'" in done.stdout


# ---------------------------------------------------------------------------------------- outputs and Ctrl-C
from cli_helpers import assert_one_line_error, interrupt_when, leftovers  # noqa: E402


def _fails(name: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / name), *args], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture
def still_store(tmp_path):
    """Two members that stand still on Hopper (long episodes: evaluation takes a while)."""
    import numpy as np

    from ipd_zoo import FrozenMLP, Population

    pop = Population(tmp_path / "run" / "population", task="Hopper-v5", create=True)
    for scale in (0.0, 0.1):
        pop.freeze(FrozenMLP((np.full((11, 3), scale),), (np.zeros(3),), ("tanh",)))
    return pop


def test_evaluate_json_that_is_a_folder_fails_before_evaluating(still_store, tmp_path):
    done = _fails("evaluate_population.py", str(still_store.path), "--json", str(tmp_path))
    assert_one_line_error(done, f"--json {tmp_path} is a folder")
    assert "deterministic episodes" not in done.stdout  # nothing was evaluated


def test_evaluate_json_where_nothing_can_be_written(still_store):
    done = _fails("evaluate_population.py", str(still_store.path), "--json", "/sys/figures.json")
    assert_one_line_error(done, "--json /sys/figures.json", "cannot write in /sys")


@pytest.mark.slow  # evaluates until interrupted
def test_evaluate_ctrl_c_is_one_line_and_writes_no_json(still_store, tmp_path):
    out = tmp_path / "figures.json"
    argv = [sys.executable, str(ROOT / "scripts" / "evaluate_population.py"), str(still_store.path),
            "--episodes", "500", "--json", str(out)]
    done = interrupt_when(argv, "deterministic episodes each")
    assert_one_line_error(done, "ipd-evaluate: interrupted", status=130)
    assert not out.exists() and not leftovers(tmp_path)


def test_plot_out_that_is_a_folder(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_text(json.dumps({"env": "Hopper-v5", "method": "ipd", "members": []}))
    done = _fails("plot_population.py", str(run), "--out", str(tmp_path))
    assert_one_line_error(done, f"--out {tmp_path} is a folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_summarise_a_missing_directory(tmp_path):
    missing = tmp_path / "no-such-run"
    done = _fails("summarise_runs.py", str(missing))
    assert_one_line_error(done, f"{missing} is not a directory")
    assert done.stdout == ""  # no half table
    (tmp_path / "unfinished").mkdir()
    assert_one_line_error(_fails("summarise_runs.py", str(tmp_path / "unfinished")), "has no summary.json")


def _fake_run(run: Path, finished: bool = True) -> None:
    for sub in ("population/members/member_000", "checkpoints", "eval", "tensorboard/member_000"):
        (run / sub).mkdir(parents=True, exist_ok=True)
    (run / "run_config.json").write_text("{}")
    (run / "metrics.csv").write_text("member,iteration\n0,1\n")
    (run / "population" / "manifest.json").write_text("{}")
    (run / "population" / ".lock").write_text("")
    (run / "population" / "members" / "member_000" / "weights.npz").write_bytes(b"w")
    (run / "checkpoints" / "member_000.pt").write_bytes(b"c")
    (run / "eval" / "member_000.npz").write_bytes(b"e")
    if finished:
        (run / "summary.json").write_text(json.dumps({"members": [{"name": "member_000"}]}))


def test_archive_grid_copies_what_the_report_needs_and_no_checkpoints(tmp_path):
    grid = tmp_path / "grid"
    _fake_run(grid / "Hopper-v5" / "ppo")
    _fake_run(grid / "r0=0.5" / "Hopper-v5" / "ipd")
    (grid / "r0=0.5" / "Hopper-v5" / "ppo").symlink_to("../../Hopper-v5/ppo")
    (grid / "grid.json").write_text("{}")
    dest = tmp_path / "repo" / "data" / "grid"
    done = _script("archive_grid.py", str(grid), str(dest))
    assert "2 population runs copied" in done.stdout
    files = sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file() and not p.is_symlink())
    for run in ("Hopper-v5/ppo", "r0=0.5/Hopper-v5/ipd"):
        for name in ("run_config.json", "summary.json", "metrics.csv", "population/manifest.json",
                     "population/members/member_000/weights.npz"):
            assert f"{run}/{name}" in files
    assert not [f for f in files if f.startswith(("checkpoints", "eval", "tensorboard")) or "/checkpoints/" in f
                or "/eval/" in f or "/tensorboard/" in f or f.endswith(".lock")]
    link = dest / "r0=0.5" / "Hopper-v5" / "ppo"
    assert link.is_symlink() and (link / "summary.json").is_file()  # relative: it still resolves in the copy
    assert not (tmp_path / "repo" / "data" / "grid.partial").exists()
    assert (dest / "ARCHIVE").is_file()
    # the grid itself, a folder inside it, or a folder that is not an archive is never replaced
    for bad, fragment in ((grid, "may not be the grid"), (grid / "Hopper-v5" / "copy", "may not be the grid"),
                          (tmp_path / "repo", "not an archive")):
        done = subprocess.run([sys.executable, str(ROOT / "scripts" / "archive_grid.py"), str(grid), str(bad)],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode != 0 and fragment in done.stderr, done.stderr
    assert (grid / "Hopper-v5" / "ppo" / "checkpoints" / "member_000.pt").is_file()
    # an unfinished population is refused, and the earlier archive is left as it was
    (grid / "r0=0.5" / "Hopper-v5" / "ipd" / "summary.json").unlink()
    refused = subprocess.run([sys.executable, str(ROOT / "scripts" / "archive_grid.py"), str(grid), str(dest)],
                             capture_output=True, text=True, timeout=120)
    assert refused.returncode != 0 and "has not finished" in refused.stderr
    assert (dest / "r0=0.5" / "Hopper-v5" / "ipd" / "summary.json").is_file()
