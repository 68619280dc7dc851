"""scripts/bench_time_to_return.py: records per run, resumes, reached/not reached, bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import load_script

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "bench_time_to_return.py"
LEARNERS = ("ours", "sb3", "cleanrl")
FIELDS = ("learner", "task", "seed", "target", "max_steps", "reached", "steps", "t_process", "t_loop", "best_rolling",
          "stopped", "iterations", "setup_s", "total_steps", "total_t_process", "total_t_loop", "torch_threads_used",
          "curve")


def _bench(out: Path, target: str, *extra: str, timeout: int = 600) -> subprocess.CompletedProcess:
    # Two iterations at most, a 1-iteration rolling mean, one thread each (the machine may be loaded).
    return subprocess.run(
        [sys.executable, str(SCRIPT), "--tasks", "Hopper-v5", "--targets", f"Hopper-v5={target}", "--seeds", "0",
         "--learners", ",".join(LEARNERS), "--max-steps", "4096", "--window", "1", "--torch-threads", "1",
         "--out", str(out), *extra],
        capture_output=True, text=True, timeout=timeout, cwd=out.parent,
    )


def _load():
    """The script as a module."""
    return load_script(SCRIPT)


def _runs(out: Path) -> dict[str, dict]:
    data = json.loads(out.read_text())
    assert data["iteration_steps"] == 2048
    return {r["learner"]: r for r in data["runs"]}


@pytest.mark.slow
def test_every_learner_reaches_minus_inf_at_once_and_a_rerun_skips_them(tmp_path):
    out, md = tmp_path / "ttr.json", tmp_path / "ttr.md"
    done = _bench(out, "-inf", "--report", str(md))
    assert done.returncode == 0, done.stderr[-3000:]
    runs = _runs(out)
    assert sorted(runs) == sorted(LEARNERS)
    for learner, r in runs.items():
        assert set(FIELDS) <= set(r), f"{learner} lacks {set(FIELDS) - set(r)}"
        # Any finished episode reaches -inf: the first iteration stops the run.
        assert r["reached"] and r["stopped"] == "target" and r["iterations"] == 1 and r["steps"] == 2048, r
        assert r["target"] is None  # strict JSON: the infinite target is written as null
        assert 0 < r["setup_s"] < r["t_process"] and 0 < r["t_loop"] < r["t_process"]
        assert r["torch_threads_used"] == 1
        curve = r["curve"]
        assert curve["steps"] == [2048] and curve["episodes"][0] > 0
        # Hopper's random-policy episodes are short; the raw return is a few tens, not a normalised figure.
        assert 1 < curve["return"][0] < 200
    table = md.read_text()
    assert table in done.stdout
    for learner in LEARNERS:
        assert f"| Hopper-v5 | -inf | {learner} | 1/1 |" in table

    before = out.read_bytes()
    again = _bench(out, "-inf", timeout=120)
    assert again.returncode == 0, again.stderr[-3000:]
    assert all(f"skip {learner} Hopper-v5 seed 0" in again.stdout for learner in LEARNERS)
    assert out.read_bytes() == before

    # The same file with other settings is refused, not mixed.
    other = _bench(out, "100", timeout=120)
    assert other.returncode == 2 and "already has" in other.stderr and "target" in other.stderr


@pytest.mark.slow
def test_plus_inf_is_never_reached_and_the_run_is_kept(tmp_path):
    out = tmp_path / "ttr.json"
    done = _bench(out, "inf")
    assert done.returncode == 0, done.stderr[-3000:]
    runs = _runs(out)
    assert sorted(runs) == sorted(LEARNERS)
    for learner, r in runs.items():
        assert not r["reached"] and r["stopped"] == "max_steps", r
        assert r["steps"] is None and r["t_process"] is None and r["t_loop"] is None
        assert r["iterations"] == 2 and r["total_steps"] == 4096 and r["curve"]["steps"] == [2048, 4096]
        assert math.isfinite(r["best_rolling"]) and r["best_rolling"] == max(r["curve"]["rolling"])
        assert r["total_t_loop"] < r["total_t_process"]
    assert "| Hopper-v5 | inf | sb3 | 0/1 (best" in done.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["--learners", "ours,rllib"], "unknown learner 'rllib'"),
        (["--tasks", "Walker2d-v5"], "no target for Walker2d-v5"),
        (["--targets", "Hopper-v5:2000"], "TASK=RETURN"),
        (["--tasks", "NoSuchTask-v0", "--targets", "NoSuchTask-v0=1"], "unknown task 'NoSuchTask-v0'"),
        (["--max-steps", "1000"], "less than one iteration"),
        (["--seeds", "0,0"], "repeated"),
        (["--ours-ppo", '{"widht": 3}'], "--ours-ppo: unknown PPO settings widht"),
        (["--ours-ppo", '{"torch_threads": 2}'], "use --torch-threads instead"),
        (["--ours-ppo", "[128]"], "expected a JSON object, got '[128]'"),
    ],
)
def test_bad_input_is_a_usage_error(tmp_path, args, message):
    done = subprocess.run([sys.executable, str(SCRIPT), "--out", str(tmp_path / "x.json"), *args],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr
    assert not (tmp_path / "x.json").exists()


@pytest.mark.slow
def test_ours_with_other_ppo_fields_is_recorded_and_not_mixed_with_the_defaults(tmp_path):
    out = tmp_path / "ttr.json"
    wide = '{"actor_hidden": [16, 16], "critic_hidden": [16, 16]}'
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--tasks", "Hopper-v5", "--targets", "Hopper-v5=-inf", "--seeds", "0",
         "--learners", "ours", "--max-steps", "2048", "--window", "1", "--torch-threads", "1", "--out", str(out),
         "--ours-ppo", wide],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    run = _runs(out)["ours"]
    assert run["ours_ppo"] == {"actor_hidden": [16, 16], "critic_hidden": [16, 16]} and run["reached"]
    assert 'ours with PPOConfig fields {"actor_hidden": [16, 16]' in done.stdout
    # The defaults are another run: refused in the same file, naming the setting.
    again = subprocess.run(
        [sys.executable, str(SCRIPT), "--tasks", "Hopper-v5", "--targets", "Hopper-v5=-inf", "--seeds", "0",
         "--learners", "ours", "--max-steps", "2048", "--window", "1", "--torch-threads", "1", "--out", str(out)],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )
    assert again.returncode == 2 and "already has ours Hopper-v5 seed 0 with ours_ppo" in again.stderr


def test_a_record_from_before_the_network_sizes_were_recorded_reads_as_64_64(tmp_path):
    """The defaults became 128-128 on 2026-12-23: a record without ``ours_hidden`` trained 64-64
    (unless its ``ours_ppo`` said otherwise), so today's defaults must not resume into its file."""
    bench = _load()
    settings = bench.BenchSettings(tasks=("Hopper-v5",), targets={"Hopper-v5": 2000.0}, learners=("ours",),
                                   seeds=(0,), out=tmp_path / "ttr.json")
    assert settings.run_settings("Hopper-v5", "ours")["ours_hidden"] == {"actor_hidden": [128, 128],
                                                                          "critic_hidden": [128, 128]}
    assert "ours_hidden" not in settings.run_settings("Hopper-v5", "sb3")
    old = {"learner": "ours", "task": "Hopper-v5", "seed": 0,
           **{k: v for k, v in settings.run_settings("Hopper-v5", "ours").items() if k != "ours_hidden"}}
    with pytest.raises(ValueError, match=r"ours_hidden \{'actor_hidden': \[64, 64\], 'critic_hidden': \[64, 64\]\} "
                                         r"\(asked: \{'actor_hidden': \[128, 128\]"):
        bench._check_resumable([old], settings)
    # The same old record with 128-128 asked through ours_ppo is the run asked for.
    wide = {"actor_hidden": [128, 128], "critic_hidden": [128, 128]}
    bench._check_resumable([{**old, "ours_ppo": wide}], bench.BenchSettings(
        tasks=("Hopper-v5",), targets={"Hopper-v5": 2000.0}, learners=("ours",), seeds=(0,), out=tmp_path / "ttr.json",
        ours_ppo=wide))


@pytest.mark.parametrize("num_steps, batch", [(384, 3072), (96, 768)])
def test_a_batch_that_does_not_divide_the_iteration_is_refused_before_anything_runs(tmp_path, num_steps, batch):
    done = subprocess.run([sys.executable, str(SCRIPT), "--learners", "ours", "--tasks", "Hopper-v5",
                           "--targets", "Hopper-v5=1", "--out", str(tmp_path / "x.json"),
                           "--ours-ppo", f'{{"num_steps": {num_steps}, "num_minibatches": 8}}'],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert f"the batch (num_envs * num_steps = {batch}) must divide the benchmark's iteration of 2048" in done.stderr
    assert not (tmp_path / "x.json").exists()


def test_updates_of_a_smaller_batch_are_recorded_together_once_per_2048_steps():
    bench = _load()
    assert bench.ours_batches_per_iteration({"num_steps": 64, "num_minibatches": 8}) == 4
    with pytest.raises(ValueError, match="--ours-ppo: .*widht"):
        bench.ours_batches_per_iteration({"widht": 3})

    class FakePPO:  # each update: 512 steps, and the episodes it ended as (mean, count)
        def __init__(self, updates):
            self.updates, self.global_step, self.trained = list(updates), 0, 0

        def train_iteration(self):
            mean, count = self.updates[self.trained]
            self.trained += 1
            self.global_step += 512
            return {"episode_return_mean": mean if count else math.nan, "episodes": count}

    updates = [(10.0, 1), (20.0, 3), (0.0, 0), (50.0, 1),   # (10 + 60 + 50) / 5 = 24
               (100.0, 2), (0.0, 0), (0.0, 0), (0.0, 0),    # 100, from its own episodes only
               (7.0, 1)]                                    # beyond the last whole iteration

    def run(target):
        tracker = bench.ReturnTracker(target=target, window=1, max_seconds=None, spawned_at=0.0, label="fake")
        tracker.start_loop()
        ppo = FakePPO(updates)
        bench.train_pooled(ppo, tracker, pooled=4, iterations=2)
        return tracker, ppo

    tracker, ppo = run(math.inf)
    assert tracker.curve["steps"] == [2048, 4096] and ppo.trained == 8  # the ninth update is never trained
    assert tracker.curve["return"] == [24.0, 100.0] and tracker.curve["episodes"] == [5, 2]
    tracker, ppo = run(20.0)  # reached at the first iteration: nothing more is trained
    assert tracker.curve["steps"] == [2048] and ppo.trained == 4
    assert tracker.reached_at["steps"] == 2048 and tracker.stopped == "target"


@pytest.mark.slow
def test_a_smaller_batch_is_recorded_once_per_2048_steps_with_its_episodes_pooled(tmp_path):
    out = tmp_path / "ttr.json"
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--tasks", "Hopper-v5", "--targets", "Hopper-v5=inf", "--seeds", "0",
         "--learners", "ours", "--max-steps", "4096", "--window", "1", "--torch-threads", "1", "--out", str(out),
         "--ours-ppo", '{"num_envs": 2, "num_steps": 256, "num_minibatches": 8, "actor_hidden": [16, 16], '
                       '"critic_hidden": [16, 16]}'],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    run = _runs(out)["ours"]
    # Eight updates of 512 steps, recorded as two iterations of 2048.
    assert run["curve"]["steps"] == [2048, 4096] and run["iterations"] == 2 and run["total_steps"] == 4096
    # Random-policy Hopper episodes last about 20-30 steps: the first 2048 steps end some 70-100 of them,
    # where one 512-step update alone would end about a quarter as many. (Later ones run longer.)
    assert run["curve"]["episodes"][0] >= 60, run["curve"]


def _finished(bench, settings, learner: str, seed: int, t: float | None, total: float | None = None) -> dict:
    """A results record of ``settings`` as a run writes it: reached in ``t`` s, or not (``t`` None)
    after ``total`` s."""
    reached = t is not None
    return {"learner": learner, "task": "Hopper-v5", "seed": seed, **settings.run_settings("Hopper-v5", learner),
            "reached": reached, "stopped": "target" if reached else "max_seconds",
            "steps": 100_000 if reached else None, "t_process": t, "t_loop": None if t is None else t - 1.0,
            "total_t_process": t if reached else total, "total_t_loop": (t if reached else total) - 1.0,
            "total_steps": 100_000, "best_rolling": 2000.0 if reached else 1500.0, "iterations": 49, "setup_s": 1.0,
            "torch_threads_used": 1, "torch": "2.13.0", "curve": {},
            "machine": {"node": "test", "cpus": 2, "platform": "test"}, "date": "2026-12-24T00:00:00"}


def _settings(bench, tmp_path, seeds=(0, 1, 2, 3), learners=("ours", "sb3")):
    return bench.BenchSettings(tasks=("Hopper-v5",), targets={"Hopper-v5": 2000.0}, learners=learners, seeds=seeds,
                               out=tmp_path / "ours.json")


def test_the_speed_up_over_the_seeds_is_a_ratio_of_mean_times_with_its_interval(tmp_path):
    from agents.reporting.intervals import bootstrap_ratio_interval

    bench = _load()
    settings = _settings(bench, tmp_path)
    ours_t, sb3_t = [40.0, 50.0, 60.0, 90.0], [300.0, 200.0, 250.0, 400.0]
    ours = {s: _finished(bench, settings, "ours", s, t) for s, t in enumerate(ours_t)}
    sb3 = {s: _finished(bench, settings, "sb3", s, t) for s, t in enumerate(sb3_t)}
    interval, kind = bench.speed_up_interval(ours, sb3, "t_process")
    want = bootstrap_ratio_interval(sb3_t, ours_t)
    assert kind == "=" and (interval.estimate, interval.low, interval.high) == (want.estimate, want.low, want.high)
    assert interval.estimate == pytest.approx(1150 / 240)
    table = bench.report([*ours.values(), *sb3.values()], settings)
    line = next(x for x in table.splitlines() if "as mean times" in x)
    assert f": {want.estimate:.2f}x [{want.low:.2f}, {want.high:.2f}] (bootstrap 95 %" in line
    assert "4 of its runs against 4 of ours" in line
    assert want.low < 5.0 < want.high and line.endswith(": indistinguishable from the 5x goal")
    # The median line gives the figure and the count of seeds at 5x, and decides nothing.
    median = next(x for x in table.splitlines() if "median per seed" in x)
    assert "at least 5x on 1 of 4 seeds" in median and "met" not in median  # 7.5, 4, 4.17, 4.44
    # Fewer than two usable runs on a side (a run without a time is left out): no interval.
    assert bench.speed_up_interval({0: ours[0]}, sb3, "t_process") is None
    assert bench.speed_up_interval({0: ours[0], 1: {**ours[1], "t_process": 0.0}}, sb3, "t_process") is None
    # Two a side: the figure, but no verdict on the goal.
    two = bench.report([ours[0], ours[1], sb3[0], sb3[1]], _settings(bench, tmp_path, seeds=(0, 1)))
    assert "too few runs to decide the 5x goal (at least 3 a side)" in two


@pytest.mark.parametrize(
    "low, high, kind, said",
    [(5.5, 9.0, "=", "above"), (3.0, 4.9, "=", "below"), (4.0, 6.0, "=", "indistinguishable from"),
     (5.5, 9.0, ">=", "above"), (4.0, 6.0, ">=", "undecided (a bound) against"),
     (3.0, 4.9, ">=", "undecided (a bound) against"),  # SB3's true times may be longer: not below
     (3.0, 4.9, "<=", "below"), (5.5, 9.0, "<=", "undecided (a bound) against"),
     (4.0, 6.0, "<=", "undecided (a bound) against"),
     (5.5, 9.0, "?", "undecided (a bound) against"), (3.0, 4.9, "?", "undecided (a bound) against")],
)
def test_a_bound_decides_only_in_its_own_direction(low, high, kind, said):
    from agents.reporting.intervals import Interval

    assert _load().speed_up_verdict(Interval((low + high) / 2, low, high), kind, 5.0) == said


def test_runs_that_did_not_reach_the_target_make_the_speed_up_a_bound(tmp_path):
    bench = _load()
    settings = _settings(bench, tmp_path, seeds=(0, 1))
    ours = {0: _finished(bench, settings, "ours", 0, 50.0), 1: _finished(bench, settings, "ours", 1, 60.0)}
    sb3 = {0: _finished(bench, settings, "sb3", 0, 300.0), 1: _finished(bench, settings, "sb3", 1, None, total=900.0)}
    interval, kind = bench.speed_up_interval(ours, sb3, "t_process")
    assert kind == ">=" and interval.estimate == pytest.approx(1200 / 110)  # SB3's unfinished run at its 900 s
    ours[1] = _finished(bench, settings, "ours", 1, None, total=900.0)
    assert bench.speed_up_interval(ours, sb3, "t_process")[1] == "?"
    assert bench.speed_up_interval(ours, {0: sb3[0], 1: _finished(bench, settings, "sb3", 1, 250.0)},
                                   "t_process")[1] == "<="
    # In the report: SB3 short on one of three seeds, so the ratio is a lower bound, and one above the
    # goal's interval does not decide it below.
    three = _settings(bench, tmp_path, seeds=(0, 1, 2))
    runs = [_finished(bench, three, "ours", s, 100.0 + s) for s in range(3)]
    runs += [_finished(bench, three, "sb3", 0, 300.0), _finished(bench, three, "sb3", 1, 350.0),
             _finished(bench, three, "sb3", 2, None, total=400.0)]
    line = next(x for x in bench.report(runs, three).splitlines() if "as mean times" in x)
    assert ": ≥3.47x [" in line and line.endswith(": undecided (a bound) against the 5x goal")


def test_report_only_tables_the_runs_of_out_and_include_without_training(tmp_path):
    bench = _load()
    settings = _settings(bench, tmp_path, seeds=(0, 1))
    bench.write_runs(tmp_path / "ours.json", [_finished(bench, settings, "ours", s, 50.0 + s) for s in (0, 1)])
    bench.write_runs(tmp_path / "sb3.json", [_finished(bench, settings, "sb3", s, 300.0 + s) for s in (0, 1)])
    before = (tmp_path / "ours.json").read_bytes()
    base = [sys.executable, str(SCRIPT), "--tasks", "Hopper-v5", "--targets", "Hopper-v5=2000", "--learners", "ours,sb3",
            "--seeds", "0,1", "--out", str(tmp_path / "ours.json"), "--report-only"]
    done = subprocess.run([*base, "--include", str(tmp_path / "sb3.json"), "--report", str(tmp_path / "t.md")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "| Hopper-v5 | 2000 | sb3 | 2/2 |" in done.stdout and "| Hopper-v5 | 2000 | ours | 2/2 |" in done.stdout
    assert "ours' speed-up over sb3 as mean times, 2 of its runs against 2 of ours" in done.stdout
    assert "run sb3" not in done.stdout and "skip" not in done.stdout  # nothing trained, nothing looked for
    assert (tmp_path / "ours.json").read_bytes() == before
    assert (tmp_path / "t.md").read_text().strip() in done.stdout

    # A run in two files, another setting's runs, a missing file or --out: refused, naming the problem.
    bench.write_runs(tmp_path / "twice.json", [_finished(bench, settings, "ours", 1, 70.0)])
    other = bench.BenchSettings(tasks=("Hopper-v5",), targets={"Hopper-v5": 1000.0}, learners=("sb3",), seeds=(0,),
                                out=tmp_path / "x.json")
    bench.write_runs(tmp_path / "other.json", [_finished(bench, other, "sb3", 0, 100.0)])
    bench.write_runs(tmp_path / "sb3-again.json", [_finished(bench, settings, "sb3", 0, 310.0)])
    sb3, again = str(tmp_path / "sb3.json"), str(tmp_path / "sb3-again.json")
    for extra, message in [(["--include", str(tmp_path / "twice.json")], "ours Hopper-v5 seed 1 is in both"),
                           (["--include", sb3, "--include", again], "sb3 Hopper-v5 seed 0 is in both"),
                           (["--include", sb3, "--include", sb3], "is an earlier --include already"),
                           (["--include", str(tmp_path / "ours.json")], "is --out already"),
                           (["--include", str(tmp_path / "other.json")], "other.json (--include) has sb3 Hopper-v5 seed 0 "
                                                                         "with target 1000.0 (asked: 2000.0): pass the "
                                                                         "settings its runs were made with"),
                           (["--include", str(tmp_path / "none.json")], "none.json: no such file"),
                           (["--targets", "Hopper-v5=1000"], "ours.json has ours Hopper-v5 seed 0 with target 2000.0 "
                                                            "(asked: 1000.0): pass the settings"),
                           (["--seeds", "7"], "hold no runs of the tasks, learners and seeds asked")]:
        refused = subprocess.run([*base, *extra], capture_output=True, text=True, timeout=120)
        assert refused.returncode == 2 and message in refused.stderr, (extra, refused.stderr)
    # --include without --report-only would train what the file already holds: refused.
    training = subprocess.run([*base[:-1], "--include", sb3], capture_output=True, text=True, timeout=120)
    assert training.returncode == 2 and "use it with --report-only" in training.stderr
    # The included files alone are a table; no file at all is refused.
    alone = subprocess.run([*base[:-2], str(tmp_path / "absent.json"), "--report-only", "--include", sb3,
                            "--learners", "sb3"], capture_output=True, text=True, timeout=120)
    assert alone.returncode == 0 and "| Hopper-v5 | 2000 | sb3 | 2/2 |" in alone.stdout, alone.stderr
    missing = subprocess.run([*base[:-2], str(tmp_path / "absent.json"), "--report-only"],
                             capture_output=True, text=True, timeout=120)
    assert missing.returncode == 2 and "hold no runs of the tasks" in missing.stderr
