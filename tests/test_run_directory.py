"""The run directory through the training command: one writer, interruptions, full disks,
damaged evaluation files, moved and grown runs. Each test ends by showing the directory is
still usable (the same command, or the next one, succeeds)."""

from __future__ import annotations

import errno
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.apps.train import main
from agents.learn.ppo import PPO
from agents.runs.locks import DirectoryLock
from agents.runs.checkpoints import load_visited_states
from agents.runs.run_dir import RunDirectoryError
from ipd_zoo import Population

ROOT = Path(__file__).resolve().parents[1]
#: 1 member of 4 iterations of 2 x 128 steps, checkpointed only at the end (the default every 10).
FLAGS = ["--members", "1", "--timesteps", "1024", "--num-envs", "2", "--num-steps", "128", "--eval-episodes", "1",
         "--no-progress", "--ppo", '{"num_minibatches": 2, "update_epochs": 1}']


def _rows(path: Path) -> list[tuple[str, str]]:
    lines = path.read_text().splitlines()[1:]
    return [tuple(line.split(",")[:2]) for line in lines]


def _interrupt_at(monkeypatch, call: int, method: str = "train_iteration") -> None:
    """Ctrl-C during the ``call``-th call of ``PPO.<method>`` (after the earlier ones finished)."""
    original, calls = getattr(PPO, method), {"n": 0}

    def interrupted(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == call:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    monkeypatch.setattr(PPO, method, interrupted)


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished 1-member run; tests copy it."""
    out = tmp_path_factory.mktemp("finished") / "run"
    assert main(["--out", str(out), *FLAGS]) == 0
    return out


def _copy(finished: Path, tmp_path: Path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(finished, out)
    config = json.loads((out / "run_config.json").read_text())
    (out / "run_config.json").write_text(json.dumps({**config, "out": str(out)}))
    return out


def _snapshot(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.name != ".lock"}


# ---------------------------------------------------------------------- one writer
def test_a_second_writer_is_refused_and_temporaries_are_cleaned_by_the_holder(finished, tmp_path, capsys):
    out = _copy(finished, tmp_path)
    stale = [out / ".tmp-metrics.csv-0123456789ab", out / "checkpoints" / ".tmp-member_000.pt-abc",
             out / "eval" / ".tmp-member_000.npz-abc"]
    for tmp in stale:
        tmp.write_bytes(b"half")
    before = _snapshot(out)
    capsys.readouterr()
    with DirectoryLock(out, what="run directory"):  # another train_population holds it
        assert main(["--out", str(out), *FLAGS]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert err.startswith(f"train_population: error: run directory {out} is being written by another process "
                          f"(pid {os.getpid()} on ")
    assert _snapshot(out) == before  # nothing of the holder's run touched, its temporaries included

    assert main(["--out", str(out), *FLAGS]) == 0
    assert "member_000: already in the store, skipped" in capsys.readouterr().out
    assert not any(tmp.exists() for tmp in stale)
    assert _rows(out / "metrics.csv") == [("0", str(i)) for i in range(1, 5)]


@pytest.mark.slow
def test_a_real_second_process_on_the_same_out_exits_2_at_once(finished, tmp_path):
    out = _copy(finished, tmp_path)
    with DirectoryLock(out, what="run directory"):
        done = subprocess.run([sys.executable, str(ROOT / "scripts" / "train_population.py"), "--out", str(out),
                               *FLAGS], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert f"run directory {out} is being written by another process" in done.stderr


# ---------------------------------------------------------------------- Ctrl-C, SIGTERM, moved directories
def test_ctrl_c_keeps_the_last_finished_iteration_and_says_how_to_resume(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    _interrupt_at(monkeypatch, 3)  # during iteration 3 of 4; no regular checkpoint before iteration 4
    argv = ["--out", str(out), *FLAGS]
    assert main(argv) == 130
    kept, resume = capsys.readouterr().err.strip().splitlines()
    assert kept == (f"train_population: interrupted; kept 0 finished members in {out / 'population'}; "
                    f"member_000 at iteration 2/4 in {out / 'checkpoints' / 'member_000.pt'}")
    assert resume == "resume with: ipd-train-population " + shlex.join(argv)
    monkeypatch.undo()
    assert main(argv) == 0
    assert "member_000: resuming at iteration 2/4" in capsys.readouterr().out
    assert _rows(out / "metrics.csv") == [("0", str(i)) for i in range(1, 5)]


def _checkpoint(out: Path) -> dict:
    return torch.load(out / "checkpoints" / "member_000.pt", weights_only=False)


@pytest.mark.slow
def test_ctrl_c_mid_update_saves_the_state_of_the_finished_iteration(tmp_path, capsys, monkeypatch):
    """Interrupted half-way through iteration 3's update (its rollout already drawn from the RNGs),
    the checkpoint is the state after iteration 2, as a regular checkpoint there holds; and both
    resume to the same metrics."""
    mid, regular = tmp_path / "mid", tmp_path / "regular"
    _interrupt_at(monkeypatch, 3, "update")
    assert main(["--out", str(mid), *FLAGS]) == 130
    monkeypatch.undo()
    _interrupt_at(monkeypatch, 3)  # before iteration 3 starts, with a checkpoint every 2
    assert main(["--out", str(regular), *FLAGS, "--checkpoint-every", "2"]) == 130
    monkeypatch.undo()
    a, b = _checkpoint(mid), _checkpoint(regular)
    assert a["ppo"]["iteration"] == b["ppo"]["iteration"] == 2
    assert a["ppo"]["rng"] == b["ppo"]["rng"] and torch.equal(a["ppo"]["torch_rng"], b["ppo"]["torch_rng"])
    for key, value in a["ppo"]["agent"].items():
        assert torch.equal(value, b["ppo"]["agent"][key]), key
    assert main(["--out", str(mid), *FLAGS]) == 0
    assert main(["--out", str(regular), *FLAGS, "--checkpoint-every", "2"]) == 0

    def metrics(out: Path) -> list[list[str]]:  # without the timing column
        header, *rows = [line.split(",") for line in (out / "metrics.csv").read_text().splitlines()]
        return [[v for k, v in zip(header, row) if k != "sps"] for row in rows]

    assert metrics(mid) == metrics(regular) and len(metrics(mid)) == 4


def test_a_moved_run_resumes_at_its_new_place(tmp_path, capsys, monkeypatch):
    old, new = tmp_path / "old", tmp_path / "elsewhere" / "new"
    _interrupt_at(monkeypatch, 3)
    assert main(["--out", str(old), *FLAGS]) == 130
    monkeypatch.undo()
    new.parent.mkdir()
    shutil.move(old, new)
    capsys.readouterr()
    assert main(["--out", str(new), *FLAGS]) == 0
    assert "member_000: resuming at iteration 2/4" in capsys.readouterr().out
    assert json.loads((new / "run_config.json").read_text())["out"] == str(new)
    assert json.loads((new / "summary.json").read_text())["config"]["out"] == str(new)


@pytest.mark.slow
def test_sigterm_of_the_real_command_keeps_a_checkpoint(tmp_path):
    out = tmp_path / "run"
    args = [sys.executable, str(ROOT / "scripts" / "train_population.py"), "--out", str(out), "--members", "1",
            "--timesteps", "40960", "--num-envs", "2", "--num-steps", "128", "--eval-episodes", "1",
            "--no-progress", "--ppo", '{"num_minibatches": 2, "update_epochs": 1}']  # 160 iterations
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    # Iteration k's row is logged before its snapshot is taken (so an interrupt between the two
    # redoes k: resume trims the row), so only a third row says iteration 2's snapshot exists.
    while len(_rows_or_none(out / "metrics.csv")) < 3 and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be stopped"
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and "Traceback" not in err, err
    kept = err.strip().splitlines()[-2]
    assert kept.startswith("train_population: terminated; kept 0 finished members") and "member_000 at iteration" in kept
    assert _checkpoint(out)["ppo"]["iteration"] >= 2  # before the first regular checkpoint (iteration 10)


def _rows_or_none(path: Path) -> list:
    try:
        return _rows(path)
    except OSError:
        return []


# ---------------------------------------------------------------------- full disk
def test_a_full_disk_at_a_checkpoint_is_one_line_and_the_run_resumes(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    argv = ["--out", str(out), *FLAGS, "--checkpoint-every", "1"]
    real, writes = os.replace, {"n": 0}

    def full_disk(src, dst, *args, **kwargs):  # the second checkpoint cannot be written
        if str(dst).endswith(".pt"):
            writes["n"] += 1
            if writes["n"] == 2:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(src, dst, *args, **kwargs)

    monkeypatch.setattr(os, "replace", full_disk)
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert err.startswith(f"train_population: error: cannot write {out / 'checkpoints' / 'member_000.pt'}: "
                          "No space left on device; the last checkpoint is kept")
    assert _checkpoint(out)["ppo"]["iteration"] == 1  # the previous checkpoint, intact
    assert not list((out / "checkpoints").glob(".tmp-*"))
    monkeypatch.undo()
    assert main(argv) == 0
    assert "member_000: resuming at iteration 1/4" in capsys.readouterr().out
    assert _rows(out / "metrics.csv") == [("0", str(i)) for i in range(1, 5)]


# ---------------------------------------------------------------------- damaged evaluation files
def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _pickled(path: Path) -> None:
    np.savez(path, states=np.array([{"not": "states"}], dtype=object))  # loads only with pickle


@pytest.mark.parametrize("damage, cause", [(_truncate, "BadZipFile"), (_pickled, "ValueError")])
def test_a_damaged_evaluation_file_is_named_and_evaluated_again(finished, tmp_path, capsys, damage, cause):
    out = _copy(finished, tmp_path)
    path = out / "eval" / "member_000.npz"
    states = load_visited_states(path)
    summary = json.loads((out / "summary.json").read_text())
    damage(path)
    with pytest.raises(RunDirectoryError, match=f"{path} is unreadable \\({cause}"):
        load_visited_states(path)
    capsys.readouterr()
    assert main(["--out", str(out), *FLAGS]) == 0
    assert f"{path} is unreadable ({cause}" in capsys.readouterr().out
    np.testing.assert_array_equal(load_visited_states(path), states)  # the same deterministic evaluation
    again = json.loads((out / "summary.json").read_text())
    assert again["members"] == summary["members"] and again["uniqueness_matrix"] == summary["uniqueness_matrix"]


# ---------------------------------------------------------------------- growing a population
def test_more_members_grow_a_finished_population_and_fewer_are_refused(finished, tmp_path, capsys):
    out = _copy(finished, tmp_path)
    first = Population(out / "population", create=False)["member_000"].metadata
    grown = [*FLAGS[:1], "2", *FLAGS[2:]]
    capsys.readouterr()
    assert main(["--out", str(out), *grown]) == 0
    printed = capsys.readouterr().out
    assert "growing the population from 1 to 2 members: members 1..1 train against the earlier ones" in printed
    assert "member_000: already in the store, skipped" in printed
    store = Population(out / "population", create=False)
    assert [m.name for m in store.members()] == ["member_000", "member_001"]
    assert store["member_000"].metadata == first and store["member_001"].metadata["num_peers"] == 1
    assert json.loads((out / "run_config.json").read_text())["members"] == 2
    assert len(json.loads((out / "summary.json").read_text())["members"]) == 2

    before = _snapshot(out)
    assert main(["--out", str(out), *FLAGS]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"train_population: error: {out} holds 2 trained members; --members 1 would leave some out: "
                   "use --members 2 or more, or another --out")
    assert _snapshot(out) == before


# ---------------------------------------------------------------------- messages
def test_peers_from_a_run_directory_points_at_its_store(finished, tmp_path, capsys):
    out = tmp_path / "next"
    assert main(["--out", str(out), "--peers-from", str(finished), *FLAGS]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"train_population: error: --peers-from {str(finished)!r} is not a population store "
                   f"(no manifest.json); did you mean {finished / 'population'} (the run's store)?")
    assert "create=True" not in err and not out.exists()
    assert main(["--out", str(out), "--peers-from", str(finished / "population"), *FLAGS]) == 0


def test_the_report_names_a_truncated_evaluation_file(finished, tmp_path):
    from agents.runs.grid_results import GridResultsError, PopulationRuns

    out = _copy(finished, tmp_path)
    path = out / "eval" / "member_000.npz"
    _truncate(path)
    runs = PopulationRuns("Hopper-v5", "ipd", out, summary={}, config={})
    with pytest.raises(GridResultsError, match=f"cannot read the evaluation states of member_000 from {path} "):
        runs.states("member_000")


def test_other_settings_are_refused_naming_the_flags_that_resume_the_run(tmp_path):
    from agents.runs.run_dir import RunDirectory
    from agents.training.config import PopulationConfig

    run = RunDirectory(tmp_path / "run")
    old = PopulationConfig(out=str(run.path), select="best", seed=4)
    run.create(old.to_dict())
    new = PopulationConfig(out=str(run.path), select="eval", seed=4)
    with pytest.raises(ValueError, match=r"\(select: 'best' -> 'eval'\); resume it with --select best, or use"):
        run.check_settings(new.to_dict(), PopulationConfig.from_saved)
    # Layer sizes are typed as 64,64; a setting with no flag value that could be typed gets no hint.
    wide = PopulationConfig(out=str(run.path), select="best", seed=4, hidden=(32, 32))
    with pytest.raises(ValueError, match=r"hidden: \[128, 128\] -> \[32, 32\]\); resume it with --hidden 128,128, "):
        run.check_settings(wide.to_dict(), PopulationConfig.from_saved)
    peers = PopulationConfig(out=str(run.path), select="best", seed=4, peers_from="/elsewhere")
    with pytest.raises(ValueError, match=r"peers_from: None -> '/elsewhere'\); use another --out$"):
        run.check_settings(peers.to_dict(), PopulationConfig.from_saved)
    run.check_settings(old.to_dict(), PopulationConfig.from_saved)  # the same settings resume


def test_a_run_begun_under_the_old_defaults_is_refused_naming_every_flag_that_resumes_it(tmp_path):
    """PPO's defaults changed on 2026-12-23 (64-64 networks and --select best before): a run begun
    before resumes with the flags the refusal names, and only with them."""
    from agents.runs.run_dir import RunDirectory
    from agents.training.config import PopulationConfig

    run = RunDirectory(tmp_path / "run")
    # As that version wrote it: the critic's size only in the resolved record, not in `ppo`.
    old = PopulationConfig(out=str(run.path), seed=4, hidden=(64, 64), select="best",
                           ppo={"critic_hidden": (64, 64), "ent_coef": 0.01}).to_dict()
    old["ppo"] = {"ent_coef": 0.01}
    run.create(old)
    today = PopulationConfig(out=str(run.path), seed=4, ppo={"ent_coef": 0.01})
    with pytest.raises(ValueError) as refused:
        run.check_settings(today.to_dict(), PopulationConfig.from_saved)
    hint = str(refused.value).split("resume it with ", 1)[1]
    assert hint.startswith("--hidden 64,64 --select best --ppo '{\"ent_coef\": 0.01, \"critic_hidden\": [64, 64]}'")
    given = PopulationConfig(out=str(run.path), seed=4, hidden=(64, 64), select="best",
                             ppo={"ent_coef": 0.01, "critic_hidden": [64, 64]})
    run.check_settings(given.to_dict(), PopulationConfig.from_saved)


def test_a_run_whose_ppo_defaults_changed_since_it_began_is_refused_naming_the_ppo_json_that_resumes_it(
        tmp_path, monkeypatch):
    """run_config.json records every PPO setting (``ppo_resolved``); a file from before that record
    is read with the defaults of its day (``LEGACY_PPO_DEFAULTS``)."""
    from agents.runs.run_dir import RunDirectory
    from agents.training import config as config_module
    from agents.training.config import PopulationConfig

    run = RunDirectory(tmp_path / "run")
    old = PopulationConfig(out=str(run.path), ppo={"ent_coef": 0.01})
    saved = old.to_dict()
    assert saved["ppo_resolved"]["gamma"] == 0.99 and saved["ppo_resolved"]["ent_coef"] == 0.01
    assert "actor_hidden" not in saved["ppo_resolved"]  # recorded as --hidden
    saved["ppo_resolved"]["gamma"] = 0.995  # as if gamma's default had been 0.995 when it began
    run.create(saved)
    with pytest.raises(ValueError, match=r"\(ppo_resolved.gamma: 0.995 -> 0.99\); "
                                         r"resume it with --ppo '\{\"ent_coef\": 0.01, \"gamma\": 0.995\}' \(in place of any other PPO flags\), or"):
        run.check_settings(old.to_dict(), PopulationConfig.from_saved)
    run.check_settings(PopulationConfig(out=str(run.path), ppo={"ent_coef": 0.01, "gamma": 0.995}).to_dict(),
                       PopulationConfig.from_saved)

    # A file from before the record resumes under today's defaults while none has changed ...
    del saved["ppo_resolved"]
    run.settings.write_text(json.dumps(saved))
    monkeypatch.setattr(config_module, "LEGACY_PPO_DEFAULTS", {})
    run.check_settings(old.to_dict(), PopulationConfig.from_saved)
    # ... and is read with the old value of one that has.
    monkeypatch.setattr(config_module, "LEGACY_PPO_DEFAULTS", {"critic_hidden": (32, 32)})
    with pytest.raises(ValueError, match=r"ppo_resolved.critic_hidden: \[32, 32\] -> \[128, 128\]\); resume it with "
                                         r"--ppo '\{\"ent_coef\": 0.01, \"critic_hidden\": \[32, 32\]\}'"):
        run.check_settings(old.to_dict(), PopulationConfig.from_saved)
