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
