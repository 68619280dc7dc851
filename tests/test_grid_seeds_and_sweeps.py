"""ipd-reproduce: every population of a grid its own run seed (PPO keeps the grid's), older
grids resume with theirs, and --threshold / --start-step lists sweep one population per cell."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from agents.reproduction.grid import GridError, check_grid_file, resolve_grid, write_grid_file
from agents.reproduction.runner import GridRun
from agents.training.seeds import member_seed
from cli_helpers import assert_one_line_error

ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(num_envs=4, num_steps=256, eval_episodes=2, ppo={"num_minibatches": 4, "update_epochs": 2})


def _tiny_grid(out: Path, *flags: str) -> list[str]:
    """``ipd-reproduce`` on Hopper with two members of tiny PPO iterations, and the test's flags."""
    return [sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--out", str(out), "--tasks", "Hopper-v5",
            "--members", "2", "--refresh", "1", "--num-envs", "2", "--num-steps", "128", "--eval-episodes", "1",
            "--ppo", '{"num_minibatches": 2, "update_epochs": 1}', *flags]


def _members(seed: int, members: int) -> set[int]:
    return {member_seed(seed, i) for i in range(members)}


def test_every_population_of_a_grid_has_its_own_members_seeds(tmp_path):
    grid = resolve_grid(["Hopper-v5", "Walker2d-v5"], ["ppo", "ipd", "wsr", "tnb"], 10, timesteps=2048, seed=4, **SMALL)
    configs = {(p.task, p.method): grid.population_config(p.task, p.method, tmp_path) for p in grid.populations()}
    assert configs["Hopper-v5", "ppo"].seed == configs["Walker2d-v5", "ppo"].seed == 4  # as train_population --seed 4
    seeds = {cell: cfg.seed for cell, cfg in configs.items()}
    for task in grid.tasks:
        members = [_members(seeds[task, m], 10) for m in grid.methods]
        assert all(a.isdisjoint(b) for i, a in enumerate(members) for b in members[i + 1:]), seeds
    again = resolve_grid(["Hopper-v5", "Walker2d-v5"], ["ppo", "ipd", "wsr", "tnb"], 10, timesteps=2048, seed=4, **SMALL)
    assert again.seeds() == grid.seeds()  # deterministic: a rerun resumes the same populations
    other = resolve_grid(["Hopper-v5"], ["ipd"], 10, timesteps=2048, seed=5, **SMALL)
    assert other.run_seed("Hopper-v5", "ipd") != grid.run_seed("Hopper-v5", "ipd")
    recorded = grid.to_dict()
    assert recorded["seed_rule"] == "per-population"
    assert recorded["seeds"]["Hopper-v5/ipd"] == seeds["Hopper-v5", "ipd"]


def test_a_grid_begun_before_per_population_seeds_resumes_with_its_seeds(tmp_path):
    grid = resolve_grid(["Hopper-v5"], ["ppo", "ipd"], 2, timesteps=2048, seed=3, **SMALL)
    old = grid.to_dict()
    for key in ("seed_rule", "seeds"):
        old.pop(key)
    (tmp_path / "grid.json").write_text(json.dumps(old))
    run = GridRun(grid, tmp_path)
    assert {cfg.seed for cfg in run.configs.values()} == {3}
    assert len(run.notes) == 1 and "keeps run seed 3" in run.notes[0]
    assert run.grid.to_dict() == old  # so check_grid_file finds the same grid
    fresh = GridRun(grid, tmp_path / "new")
    assert fresh.notes == [] and fresh.configs[next(p for p in fresh.configs if p.method == "ipd")].seed != 3


@pytest.mark.parametrize("preset", ["default", "paper"])
def test_a_grid_begun_under_the_old_defaults_resumes_with_them(tmp_path, preset):
    """A grid.json without ``defaults`` was written when PPO's networks were 64-64 and the rule
    ``best``: its populations keep those, the file compares equal, and a new folder gets today's."""
    from agents.reproduction.grid import DEFAULTS

    grid = resolve_grid(["Hopper-v5"], ["ppo", "ipd"], 2, timesteps=2048, seed=3, preset=preset, **SMALL)
    assert grid.to_dict()["defaults"] == DEFAULTS == 2
    old = grid.to_dict()
    old.pop("defaults")
    if preset == "default":
        old["per_task"]["Hopper-v5"]["hidden"] = [64, 64]  # what generation 1 resolved
    (tmp_path / "grid.json").write_text(json.dumps(old))
    run = GridRun(grid, tmp_path)
    assert run.grid.to_dict() == old  # so check_grid_file finds the same grid
    assert any("before 2026-12-23" in note for note in run.notes)
    for cfg in run.configs.values():
        assert cfg.select == "best"
        assert cfg.ppo_config().critic_hidden == (64, 64)
        assert cfg.hidden == ((64, 64) if preset == "default" else (32, 10))
    # Asking for the rule such a grid already has is the same grid.
    explicit = resolve_grid(["Hopper-v5"], ["ppo", "ipd"], 2, timesteps=2048, seed=3, preset=preset, select="best",
                            **SMALL)
    assert GridRun(explicit, tmp_path).grid.to_dict() == old
    fresh = GridRun(grid, tmp_path / "new")
    assert fresh.notes == []
    for cfg in fresh.configs.values():
        assert cfg.select == ("eval" if preset == "default" else "best")  # the paper preset: the official rule
        # today's networks, but the paper preset keeps the official implementation's 64-64 critic
        assert cfg.ppo_config().critic_hidden == ((128, 128) if preset == "default" else (64, 64))
        assert cfg.hidden == ((128, 128) if preset == "default" else (32, 10))
    described = "\n".join(fresh.grid.describe(cores=2))
    assert f"(critic {'128,128' if preset == 'default' else '64,64'})" in described
    assert "(critic 64,64)" in "\n".join(run.grid.describe(cores=2))
    assert "checkpoint rule: --select best" in "\n".join(run.grid.describe(cores=2))
    assert f"checkpoint rule: --select {'eval' if preset == 'default' else 'best'}" in described


def test_a_sweep_has_one_population_per_cell_and_ppo_once_per_task(tmp_path):
    grid = resolve_grid(["Hopper-v5"], ["ipd", "wsr"], 2, timesteps=2048, seed=0, thresholds=(0.6, 1.0),
                        start_steps=(20, 100), seed_peers="ppo", **SMALL)
    dirs = sorted(p.directory("").as_posix() for p in grid.populations())
    assert dirs == sorted(["Hopper-v5/ppo"] + [f"r0={r},tS={t}/Hopper-v5/{m}" for r in ("0.6", "1")
                                                 for t in (20, 100) for m in ("ipd", "wsr")])
    cfg = grid.population_config("Hopper-v5", "wsr", tmp_path, "r0=1,tS=20")
    assert (cfg.threshold, cfg.start_step, cfg.out) == (1.0, 20, str(tmp_path / "r0=1,tS=20" / "Hopper-v5" / "wsr"))
    assert cfg.peers_from == str(tmp_path / "Hopper-v5" / "ppo" / "population")  # the one PPO population
    assert len(set(grid.seeds().values())) == len(dirs)
    one = resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=2048, thresholds=(0.6,), start_steps=(50,), **SMALL)
    assert not one.swept and [p.directory("").as_posix() for p in one.populations()] == ["Hopper-v5/ppo",
                                                                                         "Hopper-v5/ipd"]
    assert one.population_config("Hopper-v5", "ipd", tmp_path).start_step == 50
    with pytest.raises(GridError, match="auto"):
        resolve_grid(["Hopper-v5"], ["ipd"], 2, thresholds=("auto", 0.6), seed_peers="ppo")


@pytest.mark.parametrize("flag, value, message", [
    ("--start-step", "20,-1", "argument --start-step: expected whole numbers >= 0, got '-1'"),
    ("--start-step", "20,20", "argument --start-step: a value is repeated in '20,20'"),
    ("--threshold", "0.6,,1", "argument --threshold: expected comma-separated values without empties"),
    ("--threshold", "0.6,auto", "--threshold: 'auto' measures one r0 per task"),
    ("--method-settings", "[1, 2]", "--method-settings: expected a JSON object, got '[1, 2]'"),
    ("--method-settings", '{"tnb": {}}', "--method-settings: method tnb has no settings of its own"),
])
def test_bad_sweep_lists_and_grid_flags_are_one_line(tmp_path, flag, value, message):
    out = tmp_path / "grid"
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "reproduce.py"), "--tasks", "Hopper-v5",
                           "--out", str(out), flag, value, "--seed-peers", "ppo"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    # argparse's own errors come after its usage lines; the grid's are the one line
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr[-2000:]
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("ipd-reproduce: error: ") and message in last, done.stderr
    if not message.startswith("argument"):
        assert_one_line_error(done, message)
    assert not out.exists()


@pytest.mark.slow
def test_a_tiny_swept_grid_trains_every_cell_and_resumes(tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "sweep"
    argv = _tiny_grid(out, "--methods", "ipd,wsr", "--num-cpus", "2", "--seed-peers", "ppo", "--threshold", "0.6,1.0",
                      "--timesteps", "256")
    done = subprocess.run(argv, capture_output=True, text=True, timeout=400, cwd=ROOT)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "sweep: 2 cells (r0=0.6, r0=1)" in done.stdout
    seeds = {}
    for cell in ("r0=0.6", "r0=1"):
        for method in ("ipd", "wsr"):
            summary = json.loads((out / cell / "Hopper-v5" / method / "summary.json").read_text())
            seeds[cell, method] = summary["members"][0]["seed"]
            assert summary["threshold"] == float(cell[3:])
        assert (out / cell / "Hopper-v5" / "ppo").is_symlink()  # each cell reads as a grid with its baseline
        assert (out / cell / "Hopper-v5" / "ppo" / "summary.json").is_file()
    ppo = json.loads((out / "Hopper-v5" / "ppo" / "summary.json").read_text())
    assert ppo["members"][0]["seed"] == 0 and 0 not in seeds.values()
    assert len(set(seeds.values())) == 4, seeds  # members' seeds differ across methods and cells
    recorded = json.loads((out / "grid.json").read_text())
    assert recorded["thresholds"] == [0.6, 1.0]
    assert member_seed(recorded["seeds"]["r0=1/Hopper-v5/wsr"], 0) == seeds["r0=1", "wsr"]  # member 0 of that run
    again = subprocess.run(argv, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "5/5 populations complete" in again.stdout

    # ipd-report on the sweep's root: a report per cell and the cells side by side
    report = tmp_path / "report"
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "report.py"), str(out), "--out", str(report),
                           "--no-render", "--gait-episodes", "0"], capture_output=True, text=True, timeout=300,
                          cwd=ROOT)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    with open(report / "sweep.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["cell"], r["method"]) for r in rows] == [(c, m) for c in ("r0=0.6", "r0=1") for m in ("ipd", "wsr")]
    for r in rows:
        assert float(r["r0"]) == float(r["cell"][3:]) and r["tS"] == ""  # tS is not swept here
        summary = json.loads((out / r["cell"] / "Hopper-v5" / r["method"] / "summary.json").read_text())
        returns = [m["eval_return_mean"] for m in summary["members"]]
        assert float(r["eval_return"]) == pytest.approx(sum(returns) / len(returns))  # the members' mean
        assert r["members"] == "2" and float(r["state_div_vs_ppo"]) > 0  # two members: a state distance each
        with open(report / r["cell"] / "members.csv", newline="") as fh:
            cell_members = list(csv.DictReader(fh))
        assert {m["method"] for m in cell_members} == {"ppo", "ipd", "wsr"}  # the cell's report holds its baseline
        mine = [float(m["eval_return"]) for m in cell_members if m["method"] == r["method"]]
        assert sum(mine) / len(mine) == pytest.approx(float(r["eval_return"]))
        assert (report / r["cell"] / "distances_Hopper-v5.npz").is_file()
    assert (report / "sweep_Hopper-v5.png").stat().st_size > 10_000
    text = (report / "sweep.md").read_text()
    assert "| r0=0.6 | ipd |" in text and "Default the sweep supports for ipd" in text
    assert "too few members" in text  # two members a side: no return verdict, so no default (the rule says why)


def test_a_grid_passes_retries_to_every_population_and_keeps_older_grids_as_they_were():
    from agents.reproduction.grid import GridError, resolve_grid

    plain = resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=4096, preset="default")
    assert "retry_below" not in plain.to_dict()["common"]  # an older grid.json reads the same
    grid = resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=4096, preset="default", retry_below=2000, attempts=2)
    assert grid.to_dict()["common"]["retry_below"] == 2000.0
    for method in ("ppo", "ipd"):
        config = grid.population_config("Hopper-v5", method, Path("/tmp/g"))
        assert (config.retry_below, config.attempts) == (2000.0, 2)
    assert plain.population_config("Hopper-v5", "ipd", Path("/tmp/g")).retry_below is None
    with pytest.raises(GridError, match="--attempts"):
        resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=4096, preset="default", attempts=2)
    with pytest.raises(GridError, match="--attempts must be positive"):
        resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=4096, preset="default", retry_below=1.0, attempts=0)


def test_a_grid_passes_the_checkpoint_rule_and_the_peer_bar_to_every_population():
    from agents.reproduction.grid import GridError, resolve_grid

    plain = resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=4096, preset="default")
    assert not {"select", "peers_min_return"} & set(plain.to_dict()["common"])  # older grids read the same
    grid = resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=4096, preset="default", select="best",
                        peers_min_return=2000)
    for method in ("ppo", "ipd"):
        config = grid.population_config("Hopper-v5", method, Path("/tmp/g"))
        assert (config.select, config.peers_min_return) == ("best", 2000.0)
    default = plain.population_config("Hopper-v5", "ipd", Path("/tmp/g"))
    assert (default.select, default.peers_min_return) == ("eval", None)
    with pytest.raises(GridError, match="--select must be one of"):
        resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=4096, preset="default", select="mean")
    with pytest.raises(GridError, match="--peers-min-return must be a finite number"):
        resolve_grid(["Hopper-v5"], ["ipd"], 2, timesteps=4096, preset="default", peers_min_return=float("inf"))


def test_a_grid_passes_the_novelty_signal_and_each_methods_settings_to_the_populations_they_belong_to(tmp_path):
    plain = resolve_grid(["Hopper-v5"], ["ipd", "lagrangian"], 2, timesteps=4096, preset="default")
    assert not {"novelty_signal", "method_settings"} & set(plain.to_dict())  # older grids read the same
    settings = {"lagrangian": {"lagrange_init": 3.0, "lagrange_lr": 0.1}}
    grid = resolve_grid(["Hopper-v5"], ["ipd", "lagrangian"], 2, timesteps=4096, preset="default",
                        novelty_signal="step", method_settings=settings)
    lagrangian = grid.population_config("Hopper-v5", "lagrangian", Path("/tmp/g"))
    assert (lagrangian.novelty_signal, lagrangian.method_settings) == ("step", settings["lagrangian"])
    assert lagrangian.method_options().lagrange_init == 3.0  # what the member's hooks are built from
    for method in ("ppo", "ipd"):  # neither has a novelty term or settings of its own
        config = grid.population_config("Hopper-v5", method, Path("/tmp/g"))
        assert (config.novelty_signal, config.method_settings) == ("running", {})
    recorded = grid.to_dict()
    assert recorded["novelty_signal"] == "step" and recorded["method_settings"] == settings
    assert "novelty signal step: the novelty term of lagrangian" in grid.describe(1)
    assert 'lagrangian settings: {"lagrange_init": 3.0, "lagrange_lr": 0.1}' in grid.describe(1)
    # The defaults spelt out are the same grid as none, so a grid begun without the flags resumes with them.
    spelt = resolve_grid(["Hopper-v5"], ["ipd", "lagrangian"], 2, timesteps=4096, preset="default",
                         novelty_signal="running", method_settings={"lagrangian": {"lagrange_init": 0.0}})
    assert spelt.to_dict() == plain.to_dict()
    # A value is kept as its settings class made it: JSON's 2e5 steps is the whole number 200000.
    guarded = {"lagrange_return_floor": 0.9, "lagrange_reference": "/runs/hopper-ppo", "lagrange_guard_start": 2e5}
    started = resolve_grid(["Hopper-v5"], ["lagrangian"], 2, timesteps=4096, preset="default",
                           method_settings={"lagrangian": guarded}).method_settings["lagrangian"]
    assert started["lagrange_guard_start"] == 200000 and type(started["lagrange_guard_start"]) is int
    write_grid_file(tmp_path, grid)
    check_grid_file(tmp_path, grid)
    with pytest.raises(GridError, match=r"holds another grid \(novelty_signal: 'step' -> '\(unset\)'\)"):
        check_grid_file(tmp_path, resolve_grid(["Hopper-v5"], ["ipd", "lagrangian"], 2, timesteps=4096,
                                               preset="default", method_settings=settings))


@pytest.mark.parametrize("kwargs, message", [
    (dict(novelty_signal="mean"), "--novelty-signal must be one of running, step, got 'mean'"),
    (dict(methods=["ipd"], novelty_signal="step"), "--novelty-signal changes the novelty term of wsr, tnb, lagrangian"),
    (dict(method_settings={"wsr": {}}), "--method-settings names 'wsr', which is not in --methods (ppo, lagrangian)"),
    (dict(methods=["ipd"], method_settings={"ipd": {}}), "--method-settings: method ipd has no settings of its own"),
    (dict(method_settings={"lagrangian": 3}), "--method-settings: lagrangian's settings must be a JSON object"),
    (dict(method_settings={"lagrangian": {"lagrange_step": 1}}),
     "--method-settings: lagrangian has no setting 'lagrange_step' (its settings: lagrange_guard_start, lagrange_init,"),
    (dict(method_settings={"lagrangian": {"lagrange_return_floor": 0.9, "lagrange_reference": "runs/ppo"}}),
     "--method-settings: lagrangian's lagrange_reference 'runs/ppo' is relative: each population's worker reads it"),
    (dict(tasks=["Hopper-v5", "Walker2d-v5"],
          method_settings={"lagrangian": {"lagrange_return_floor": 0.9, "lagrange_reference": "/runs/hopper-ppo"}}),
     "--method-settings: lagrangian's lagrange_reference names one file for 2 tasks (Hopper-v5, Walker2d-v5)"),
    (dict(method_settings=[("lagrangian", {})]), "--method-settings must map method names to their settings"),
    (dict(method_settings={"lagrangian": {"lagrange_lr": 0}}), "--method-settings: lagrangian: --lagrange-lr must be > 0"),
])
def test_bad_method_settings_and_novelty_signals_are_refused_naming_them(kwargs, message):
    methods, tasks = kwargs.pop("methods", ["lagrangian"]), kwargs.pop("tasks", ["Hopper-v5"])
    with pytest.raises(GridError) as refused:
        resolve_grid(tasks, methods, 2, timesteps=4096, preset="default", **kwargs)
    assert message in str(refused.value)


@pytest.mark.slow
def test_a_tiny_grid_trains_the_lagrangian_with_its_settings_and_the_step_signal(tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "grid"
    argv = _tiny_grid(out, "--methods", "lagrangian", "--num-cpus", "1", "--preset", "default", "--timesteps", "512",
                      "--novelty-signal", "step",
                      "--method-settings", '{"lagrangian": {"lagrange_init": 0.5, "lagrange_lr": 0.2}}')
    done = subprocess.run(argv, capture_output=True, text=True, timeout=400, cwd=ROOT)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    saved = json.loads((out / "Hopper-v5" / "lagrangian" / "run_config.json").read_text())
    assert saved["novelty_signal"] == "step"
    assert saved["method_settings"]["lagrange_init"] == 0.5 and saved["method_settings"]["lagrange_lr"] == 0.2
    with open(out / "Hopper-v5" / "lagrangian" / "metrics.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["member"] == "1"]  # member 1 has a peer: lambda moves from 0.5
    assert len(rows) == 2 and float(rows[0]["lagrange_multiplier"]) != 0.5
    assert json.loads((out / "grid.json").read_text())["method_settings"] == {
        "lagrangian": {"lagrange_init": 0.5, "lagrange_lr": 0.2}}
    again = subprocess.run([*argv[:-1], '{"lagrangian": {"lagrange_init": 1.0, "lagrange_lr": 0.2}}'],
                           capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert_one_line_error(again, "holds another grid (method_settings.lagrangian.lagrange_init: 0.5 -> 1.0)")
