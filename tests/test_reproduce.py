"""ipd-reproduce: grid and preset resolution, grid.json, locks, status lines, bad input, and a
killed-and-resumed grid on a local Ray."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agents.apps import reproduce as cli
from agents.reproduction.grid import (
    GridError,
    check_grid_file,
    parse_list,
    resolve_grid,
    write_grid_file,
)
from agents.runs.locks import DirectoryLock, LockedError
from agents.reproduction.status_board import PopulationStatus, last_row
from agents.reproduction.runner import population_finished, train_one
from agents.runs.metrics_log import METRIC_FIELDS

ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(num_envs=4, num_steps=256, eval_episodes=2, ppo={"num_minibatches": 4, "update_epochs": 2})
SMALL_FLAGS = ["--timesteps", "4096", "--num-envs", "4", "--num-steps", "256", "--eval-episodes", "2",
               "--ppo", '{"num_minibatches": 4, "update_epochs": 2}', "--checkpoint-every", "1"]


# ---------------------------------------------------------------------- grid and presets
def test_paper_grid_budgets_presets_and_baseline():
    grid = resolve_grid(["Hopper-v5", "Walker2d-v5", "HalfCheetah-v5"], ["ipd", "tnb"], 10)
    assert grid.methods == ("ppo", "ipd", "tnb") and grid.baseline_added
    assert grid.budgets == {"Hopper-v5": 1_000_000, "Walker2d-v5": 1_600_000, "HalfCheetah-v5": 3_000_000}
    assert [grid.per_task[t]["hidden"] for t in grid.tasks] == [(32, 10), (32, 64), (32, 256)]
    assert [grid.per_task[t]["threshold"] for t in grid.tasks] == [0.6, 1.1, 1.3]
    # the longest populations are handed to Ray first
    assert [t for t, _ in grid.cells()][:3] == ["HalfCheetah-v5"] * 3
    cfg = grid.population_config("Walker2d-v5", "tnb", "/x", checkpoint_every=5)
    ppo = cfg.ppo_config()
    assert (ppo.gamma, ppo.gae_lambda, ppo.learning_rate, ppo.clip_coef, ppo.ent_coef) == (0.995, 0.97, 3e-4, 0.2, 0.01)
    assert ppo.anneal_lr and ppo.anneal_clip and not ppo.norm_obs and ppo.update_epochs == 10
    assert ppo.minibatch_size == 256 and ppo.actor_hidden == (32, 64)
    assert cfg.out == "/x/Walker2d-v5/tnb" and cfg.timesteps == 1_600_000 and not cfg.progress
    assert cfg.checkpoint_every == 5 and cfg.members == 10
    assert any("added ppo" in line for line in grid.describe())


def test_default_preset_keeps_project_defaults_and_user_ppo_wins():
    grid = resolve_grid(["Hopper-v5"], ["ppo", "ipd"], 2, timesteps=5000, preset="default",
                        ppo={"ent_coef": 0.02})
    assert not grid.baseline_added and grid.budgets == {"Hopper-v5": 5000}
    cfg = grid.population_config("Hopper-v5", "ipd", "out")
    assert cfg.hidden == (128, 128) and cfg.threshold is None and cfg.select == "eval"
    ppo = cfg.ppo_config()
    assert ppo.gamma == 0.99 and ppo.num_minibatches == 32 and ppo.ent_coef == 0.02 and ppo.norm_obs
    assert ppo.critic_hidden == (128, 128)
    paper = resolve_grid(["Hopper-v5"], ["ppo"], 2, num_envs=4, num_steps=256, ppo={"gamma": 0.9})
    assert paper.per_task["Hopper-v5"]["ppo"]["num_minibatches"] == 4  # batch 1024 / 256
    assert paper.per_task["Hopper-v5"]["ppo"]["gamma"] == 0.9


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(methods=["ipd", "nope"]), "unknown method nope"),
        (dict(members=0), "--members must be positive"),
        (dict(timesteps="lots"), "'paper' or a number"),
        (dict(tasks=["Ant-v5"]), "no paper budget for Ant-v5"),
        (dict(tasks=["Ant-v5"], timesteps=1000), "--preset paper has no settings for Ant-v5"),
        (dict(num_steps=100), "must be a multiple of it"),
        (dict(preset="fancy"), "unknown --preset"),
    ],
)
def test_bad_grids_are_refused(kwargs, message):
    settings = dict(tasks=["Hopper-v5"], methods=["ppo"], members=2) | kwargs
    with pytest.raises(GridError, match=message):
        resolve_grid(**settings)


def test_parse_list_refuses_empties_and_repeats():
    assert parse_list(" a, b ,", "tasks") == ("a", "b")
    with pytest.raises(GridError, match="more than once"):
        parse_list("ipd,ipd", "methods")
    with pytest.raises(GridError, match="empty"):
        parse_list(",", "methods")


def test_grid_file_round_trip_and_differences(tmp_path):
    grid = resolve_grid(["Hopper-v5"], ["ppo", "ipd"], 2, timesteps=2048, **SMALL)
    check_grid_file(tmp_path, grid)  # nothing there yet
    write_grid_file(tmp_path, grid)
    assert json.loads((tmp_path / "grid.json").read_text())["budgets"] == {"Hopper-v5": 2048}
    check_grid_file(tmp_path, resolve_grid(["Hopper-v5"], ["ppo", "ipd"], 2, timesteps=2048, **SMALL))
    other = resolve_grid(["Hopper-v5"], ["ppo", "wsr"], 3, timesteps=2048, **SMALL)
    with pytest.raises(GridError, match=r"members: 2 -> 3.*methods") as info:
        check_grid_file(tmp_path, other)
    assert "another grid" in str(info.value) and "\n" not in str(info.value)


def test_a_population_is_finished_when_its_summary_lists_every_member(tmp_path):
    cfg = resolve_grid(["Hopper-v5"], ["ppo"], 2, timesteps=2048, **SMALL).population_config("Hopper-v5", "ppo", tmp_path)
    run = Path(cfg.out)
    assert not population_finished(cfg)
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({"members": [{"name": "member_000"}]}))
    assert not population_finished(cfg)  # one member of two
    (run / "summary.json").write_text(json.dumps({"members": [{"name": "member_000"}, {"name": "member_001"}]}))
    assert population_finished(cfg)


def test_a_population_task_locks_records_its_pid_and_logs_its_failure(tmp_path):
    cfg = resolve_grid(["Hopper-v5"], ["ppo"], 2, timesteps=2048, **SMALL).population_config("Hopper-v5", "ppo", tmp_path)
    run = Path(cfg.out)
    with DirectoryLock(run):  # someone else is writing it
        with pytest.raises(LockedError, match="population"):
            train_one(cfg, driver_pid=os.getpid())
    run.joinpath("run_config.json").write_text(json.dumps(cfg.to_dict() | {"seed": 5}))  # another run's
    with pytest.raises(ValueError, match="other settings"):
        train_one(cfg, driver_pid=os.getpid())
    assert _read_pid(run / ".worker_pid") == os.getpid()
    log = (run / "train.log").read_text()
    assert "failed:" in log and "Traceback" in log and "other settings" in log
    with DirectoryLock(run).acquire(orphan_wait_s=0):  # released on the way out
        pass


# ---------------------------------------------------------------------- locks and status lines
def test_lock_is_exclusive_and_released(tmp_path):
    first = DirectoryLock(tmp_path / "pop", what="population").acquire()
    with pytest.raises(LockedError, match=rf"population .*pop is being written by another process \(pid {os.getpid()}"):
        DirectoryLock(tmp_path / "pop", what="population").acquire(orphan_wait_s=0)
    first.release()
    with DirectoryLock(tmp_path / "pop"):
        pass


def test_lock_of_a_dead_driver_is_waited_for_until_its_worker_ends(tmp_path):
    """A worker outliving its driver (Ray ends it seconds later) delays a rerun, it does not fail it."""
    driver = subprocess.Popen([sys.executable, "-c", "pass"])
    driver.wait()  # a pid that is gone
    # a worker holding the lock as DirectoryLock records it (plain Python: no slow package import)
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import fcntl, json, os, socket, sys, time; fh = open(sys.argv[1], 'w'); "
         "fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB); "
         f"fh.write(json.dumps({{'host': socket.gethostname(), 'pid': os.getpid(), 'driver_pid': {driver.pid}}})); "
         "fh.flush(); print('held', flush=True); time.sleep(1.5)",
         str(tmp_path / ".lock")],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        t0 = time.monotonic()
        with DirectoryLock(tmp_path).acquire(orphan_wait_s=30):
            pass
        assert time.monotonic() - t0 > 0.5  # it did wait for the holder to exit
    finally:
        holder.kill()
        holder.wait()


def test_status_reads_the_last_complete_metrics_row(tmp_path):
    metrics = tmp_path / "metrics.csv"
    assert last_row(metrics) is None
    row = {k: "" for k in METRIC_FIELDS} | {"member": "1", "iteration": "3", "global_step": "3072",
                                           "episode_return_mean": "123.4", "early_ratio": "0.25"}
    with open(metrics, "w", newline="") as fh:
        writer = csv.DictWriter(fh, METRIC_FIELDS)
        writer.writeheader()
        writer.writerow(row)
        fh.write("1,4,40")  # a row being written
    status = PopulationStatus("Hopper-v5", "ipd", members=2, steps_per_member=4096, directory=tmp_path,
                              state="running")
    status.refresh()
    assert (status.member, status.steps) == (2, 4096 + 3072)
    line = status.line()
    assert "Hopper-v5 ipd" in line and "member 2/2" in line and "return 123" in line and "early 0.25" in line
    assert "7.17k/8.19k" in line


# ---------------------------------------------------------------------- bad input on the command line
def _main(capsys, *argv: str) -> tuple[int, str]:
    code = cli.main(list(argv))
    return code, capsys.readouterr().err.strip()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--methods", "ppo,dqn"], "unknown method dqn"),
        (["--tasks", "Hopper-v9"], "unknown environment 'Hopper-v9'"),
        (["--members", "0"], "--members must be positive"),
        (["--timesteps", "0"], "--timesteps must be positive"),
        (["--ppo", "{oops"], "--ppo: not valid JSON"),
        (["--num-cpus", "2", "--address", "auto"], "--num-cpus"),
        (["--address", "auto", "--out", "relative/out"], "must be an absolute path"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, argv, message):
    argv = ["--out", str(tmp_path / "grid"), "--tasks", "Hopper-v5", "--timesteps", "2048", *argv]
    code, err = _main(capsys, *argv)
    assert code == 2 and message in err and err.count("\n") == 0 and err.startswith("ipd-reproduce: error:")
    assert not (tmp_path / "grid" / "grid.json").exists()


def test_no_tasks_is_refused_with_the_size_of_the_full_protocol(capsys, tmp_path):
    code, err = _main(capsys, "--out", str(tmp_path / "grid"))
    assert code == 2 and err.count("\n") == 0 and err.startswith("ipd-reproduce: error: name the tasks")
    assert "--tasks" in err and "--all" in err and "x 4 methods x 10 members: about 18 core-hours" in err
    assert not (tmp_path / "grid").exists()
    with pytest.raises(SystemExit) as info:  # --all is the three paper tasks: not with --tasks
        cli.main(["--all", "--tasks", "Hopper-v5"])
    assert info.value.code == 2 and "not allowed with argument" in capsys.readouterr().err


def test_help_shows_the_defaults_of_tasks_and_methods(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: ppo,ipd,wsr,tnb)" in text and "(default: 10)" in text
    assert "(required, or --all)" in text and "Hopper-v5,Walker2d-v5,HalfCheetah-v5" in text


def test_the_plan_and_its_size_are_printed_before_anything_starts(capsys, tmp_path):
    with DirectoryLock(tmp_path):  # so the grid stops right after announcing itself
        code = cli.main(["--out", str(tmp_path), "--tasks", "Hopper-v5", "--methods", "ppo", "--members", "2",
                         *SMALL_FLAGS])
    assert code == 2
    out = capsys.readouterr().out
    assert "tasks Hopper-v5; methods ppo; 2 members each" in out
    assert "size: 1 populations x 2 members, 8,192 environment steps in all" in out


def test_a_misspelt_task_is_named_with_the_closest_one_before_the_preset(capsys, tmp_path):
    code, err = _main(capsys, "--out", str(tmp_path / "grid"), "--tasks", "Hoper-v5")
    assert code == 2 and err == "ipd-reproduce: error: --tasks: unknown environment 'Hoper-v5'; did you mean Hopper-v5?"
    assert not (tmp_path / "grid").exists()


def test_a_different_grid_in_the_same_out_is_refused(capsys, tmp_path):
    write_grid_file(tmp_path, resolve_grid(["Hopper-v5"], ["ppo", "ipd"], 2, timesteps=4096, **SMALL))
    code, err = _main(capsys, "--out", str(tmp_path), "--tasks", "Hopper-v5", "--methods", "ppo,ipd",
                      "--members", "3", *SMALL_FLAGS)
    assert code == 2 and "holds another grid (members: 2 -> 3)" in err and err.count("\n") == 0


def test_a_locked_population_or_grid_is_refused_at_once(capsys, tmp_path):
    argv = ["--out", str(tmp_path), "--tasks", "Hopper-v5", "--methods", "ppo", "--members", "2", *SMALL_FLAGS]
    with DirectoryLock(tmp_path / "Hopper-v5" / "ppo"):  # another writer of that population
        t0 = time.monotonic()
        code, err = _main(capsys, *argv)
    assert code == 2 and f"population {tmp_path / 'Hopper-v5' / 'ppo'} is being written by another process" in err
    assert time.monotonic() - t0 < 10 and err.count("\n") == 0
    with DirectoryLock(tmp_path):  # another driver on the same --out
        code, err = _main(capsys, *argv)
    assert code == 2 and f"grid output {tmp_path} is being written" in err and "another ipd-reproduce" in err


# ---------------------------------------------------------------------- end to end, killed and resumed
def _wait_for(condition, timeout: float, what: str, proc: subprocess.Popen | None = None) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the driver exited ({proc.returncode}) before {what}:\n{proc.stdout.read()}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


def _read_pid(path: Path) -> int | None:
    try:
        return int(path.read_text())
    except (OSError, ValueError):
        return None


def _driver(out: Path) -> subprocess.Popen:
    argv = [sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--out", str(out), "--tasks", "Hopper-v5",
            "--methods", "ppo,ipd", "--members", "2", "--num-cpus", "2", "--refresh", "1", *SMALL_FLAGS]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
                            start_new_session=True)


def _stop(proc: subprocess.Popen) -> None:
    """End a driver we started and what is left of its embedded Ray (its process group)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


@pytest.mark.slow
def test_grid_survives_a_killed_worker_and_a_killed_driver(tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "repro"
    ipd = out / "Hopper-v5" / "ipd"
    first = _driver(out)
    try:
        _killed_worker_then_driver(first, ipd)
        _rerun_finishes(out)
    finally:
        _stop(first)  # Ray's helpers of the killed driver outlive it by a while


def _killed_worker_then_driver(first: subprocess.Popen, ipd: Path) -> None:
    # 1. kill -9 the worker training the IPD population once it has a checkpoint
    _wait_for(lambda: (ipd / "checkpoints" / "member_000.pt").exists() and _read_pid(ipd / ".worker_pid"),
              90, "the first IPD checkpoint", first)
    killed = _read_pid(ipd / ".worker_pid")
    os.kill(killed, signal.SIGKILL)
    # 2. Ray retries it in a new worker, which resumes from the checkpoint ...
    _wait_for(lambda: _read_pid(ipd / ".worker_pid") not in (None, killed), 60, "Ray's retry", first)
    retry = _read_pid(ipd / ".worker_pid")
    resumed = ("resuming at iteration", "already in the store")
    _wait_for(lambda: any(f"[pid {retry}]" in line and any(r in line for r in resumed)
                          for line in (ipd / "train.log").read_text().splitlines()),
              60, "the retry to resume", first)
    # 3. ... and then the driver itself is killed (its Ray lingers: the worker ends seconds later)
    first.send_signal(signal.SIGKILL)
    first.wait()
    assert not (ipd / "summary.json").exists(), "the run finished before the driver was killed"


def _rerun_finishes(out: Path) -> None:
    second = _driver(out)
    try:
        stdout, _ = second.communicate(timeout=150)
    finally:
        _stop(second)
    assert second.returncode == 0, stdout
    assert "2/2 populations complete" in stdout and "scripts/report.py" in stdout

    assert json.loads((out / "grid.json").read_text())["methods"] == ["ppo", "ipd"]
    for method in ("ppo", "ipd"):
        run = out / "Hopper-v5" / method
        summary = json.loads((run / "summary.json").read_text())
        assert [m["name"] for m in summary["members"]] == ["member_000", "member_001"]
        assert all(m["steps"] == 4096 for m in summary["members"])
        with open(run / "metrics.csv", newline="") as fh:
            rows = [(int(r["member"]), int(r["iteration"]), int(r["global_step"])) for r in csv.DictReader(fh)]
        # every (member, iteration) once, in order, none missing
        assert rows == [(m, i, i * 1024) for m in (0, 1) for i in (1, 2, 3, 4)], rows

    # a rerun of a finished grid trains nothing (Ray is not even started) and changes nothing
    before = {p: p.stat().st_mtime_ns for p in out.rglob("metrics.csv")}
    third = _driver(out)
    try:
        stdout, _ = third.communicate(timeout=60)
    finally:
        _stop(third)
    assert third.returncode == 0 and stdout.count("finished earlier") == 2, stdout
    assert {p: p.stat().st_mtime_ns for p in out.rglob("metrics.csv")} == before


# ---------------------------------------------------------------------- the paper's peer pool
def test_seed_peers_ppo_points_every_other_method_at_the_ppo_store(tmp_path):
    grid = resolve_grid(["Hopper-v5"], ["ipd", "wsr"], 2, timesteps=2048, preset="default",
                        threshold="auto", seed_peers="ppo", **SMALL)
    assert grid.methods == ("ppo", "ipd", "wsr")
    configs = {m: grid.population_config("Hopper-v5", m, tmp_path) for m in grid.methods}
    assert configs["ppo"].peers_from is None
    for m in ("ipd", "wsr"):
        assert configs[m].peers_from == str(tmp_path / "Hopper-v5" / "ppo" / "population")
        assert configs[m].threshold == "auto" and grid.depends_on_baseline(m)
    assert not grid.depends_on_baseline("ppo")
    assert grid.to_dict()["seed_peers"] == "ppo"
    assert "seed_peers" not in resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=2048).to_dict()  # older grid.json
    assert resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=2048, threshold=0.9).per_task["Hopper-v5"]["threshold"] == 0.9
    with pytest.raises(GridError, match="--threshold auto measures r0 on the task's ppo population"):
        resolve_grid(["Hopper-v5"], ["ipd"], 2, threshold="auto")
    with pytest.raises(GridError, match="--seed-peers must be"):
        resolve_grid(["Hopper-v5"], ["ipd"], 2, seed_peers="wsr")


@pytest.mark.slow
def test_a_seeded_grid_trains_ppo_first_and_measures_its_threshold_on_it(tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "seeded"
    argv = [sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--out", str(out), "--tasks", "Hopper-v5",
            "--methods", "ppo,ipd", "--members", "2", "--num-cpus", "2", "--refresh", "1",
            "--seed-peers", "ppo", "--threshold", "auto", *SMALL_FLAGS]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    ppo, ipd = (json.loads((out / "Hopper-v5" / m / "summary.json").read_text()) for m in ("ppo", "ipd"))
    auto = json.loads((out / "Hopper-v5" / "ipd" / "auto_threshold.json").read_text())
    assert ipd["threshold"] == auto["threshold"] > 0
    # the IPD members trained against the 2 PPO members (and the earlier IPD members)
    assert [m["num_peers"] for m in ipd["members"]] == [2, 3]
    assert all(m["uniqueness_to_peers"] is not None for m in ipd["members"])
    # the PPO population was finished before the IPD one started
    ppo_end = (out / "Hopper-v5" / "ppo" / "summary.json").stat().st_mtime
    ipd_log = (out / "Hopper-v5" / "ipd" / "train.log").read_text().splitlines()
    started = time.mktime(time.strptime(ipd_log[0][:19], "%Y-%m-%d %H:%M:%S"))
    assert started >= int(ppo_end) - 1 and len(ppo["members"]) == 2


@pytest.mark.slow
def test_a_bad_threshold_is_refused_by_the_constraint_alone_in_one_line(tmp_path):
    out = tmp_path / "grid"
    argv = [sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--out", str(out), "--tasks", "Hopper-v5",
            "--methods", "ipd", "--members", "2", "--threshold=-1", *SMALL_FLAGS]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr[-3000:]
    (line,) = done.stderr.strip().splitlines()
    assert "threshold must be a finite number >= 0, got -1.0" in line  # ConstraintSpec's own words
    assert not out.exists()
