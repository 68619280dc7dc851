"""benchmarks/steps_to_return.py: the rolling training return of bench_time_to_return, read off runs."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import load_script

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "steps_to_return.py"


def _load():
    return load_script(SCRIPT)


def _write(run: Path, returns: dict[int, list[float | None]]) -> None:
    run.mkdir()
    with (run / "metrics.csv").open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["member", "iteration", "global_step", "episode_return_mean"])
        for member, values in returns.items():
            for i, value in enumerate(values, start=1):
                out.writerow([member, i, i * 100, "nan" if value is None else value])


def test_the_rolling_mean_skips_iterations_without_episodes_and_needs_a_full_window(tmp_path):
    run = tmp_path / "run"
    # member 0: iterations 1-5 average 1800; at 6 the last five are four 2000s and an empty one (2000),
    # at 7 three 2000s, the empty one and 2500 (2125). Member 1: a high first iteration is averaged
    # with the next four once the window is full (1000), and it never gets there.
    _write(run, {0: [1000, 2000, 2000, 2000, 2000, None, 2500, 3000], 1: [5000, 0, 0, 0, 0, 0]})
    reached = _load().steps_to(run / "metrics.csv", target=2000)
    assert reached == {0: 600, 1: None}
    assert _load().steps_to(run / "metrics.csv", target=2100) == {0: 700, 1: None}
    done = subprocess.run([sys.executable, str(SCRIPT), str(run), "--target", "2100"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "m0: 700, m1: -  (1 of 2 reached 2100)" in done.stdout


def test_a_folder_without_metrics_is_named(tmp_path):
    done = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path)], capture_output=True, text=True)
    assert done.returncode != 0 and f"{tmp_path}: no metrics.csv" in done.stderr


def test_rows_of_a_smaller_batch_pool_into_iterations_weighted_by_their_episodes(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    # Batches of 1024 steps pooled per 2048: (1000 x 1 + 4000 x 3) / 4 = 3250 at step 2048, then
    # 1000 (an empty half and a half of two episodes) at 4096.
    rows = [(1024, 1000, 1), (2048, 4000, 3), (3072, "nan", 0), (4096, 1000, 2)]
    with (run / "metrics.csv").open("w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(["member", "iteration", "global_step", "episode_return_mean", "episodes"])
        out.writerows([0, i, step, value, n] for i, (step, value, n) in enumerate(rows, start=1))
    module = _load()
    metrics = run / "metrics.csv"
    assert module.steps_to(metrics, target=3000, window=1, iteration_steps=2048) == {0: 2048}
    assert module.steps_to(metrics, target=2125, window=2, iteration_steps=2048) == {0: 4096}
    assert module.steps_to(metrics, target=2126, window=2, iteration_steps=2048) == {0: None}
    # Row by row, the empty third row leaves 4000 alone in its window: 2600 is reached at 3072.
    assert module.steps_to(metrics, target=2600, window=2) == {0: 3072}
    # A last block that is not whole is dropped, as the benchmark never records it; a batch that
    # does not divide the iteration is refused, naming both.
    assert module.steps_to(metrics, target=2125, window=2, iteration_steps=3072) == {0: None}
    with pytest.raises(ValueError, match="a batch of 1024 steps .* does not divide --iteration-steps 1536"):
        module.steps_to(metrics, target=0, iteration_steps=1536)
    # Pooled per the batch itself, each row is its own iteration, its figure unchanged.
    assert module.steps_to(metrics, target=2600, window=2, iteration_steps=1024) == {0: 3072}
