"""Where a grid's throughput goes (issue 18): one population alone, two side by side as plain
processes, and two as an ``ipd-reproduce`` grid on Ray, each timed by its own ``metrics.csv``.

The issue's target: two populations in a grid train at no less than 90 % of twice one
population's idle rate. The plain pair tells the machine's own limit (two processes on these
cores, no Ray) from what the grid adds on top of it.

    python benchmarks/grid_speed.py --timesteps 61440 --out /tmp/grid-speed

Run it on an otherwise idle machine: every figure is steps per second of training (evaluation
and set-up excluded), the median of the ``sps`` column over each run's iterations.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

TASK = "Hopper-v5"


def _rate(metrics_csv: Path) -> float:
    """Median ``sps`` over a run's iterations (the median: the first, start-up iteration barely moves it)."""
    with metrics_csv.open() as f:
        rates = [float(row["sps"]) for row in csv.DictReader(f)]
    if not rates:
        raise SystemExit(f"{metrics_csv}: no iterations")
    return statistics.median(rates)


def _train_command(out: Path, seed: int, timesteps: int) -> list[str]:
    return [sys.executable, "-m", "agents.apps.train", "--env", TASK, "--method", "ppo", "--members", "1",
            "--seed", str(seed), "--timesteps", str(timesteps), "--eval-episodes", "1", "--out", str(out),
            "--no-progress"]


def alone(out: Path, timesteps: int) -> float:
    subprocess.run(_train_command(out / "alone", 0, timesteps), check=True, capture_output=True)
    return _rate(out / "alone" / "metrics.csv")


def plain_pair(out: Path, timesteps: int) -> list[float]:
    runs = [subprocess.Popen(_train_command(out / f"pair-{i}", i, timesteps), stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL) for i in range(2)]
    if any(run.wait() for run in runs):
        raise SystemExit("a plain training run failed")
    return [_rate(out / f"pair-{i}" / "metrics.csv") for i in range(2)]


def grid_pair(out: Path, timesteps: int, niceness: str | None) -> list[float]:
    """``ipd-reproduce`` with two independent populations (PPO and IPD at one member: no peers)."""
    env = dict(os.environ)
    if niceness is not None:
        env["RAY_worker_niceness"] = niceness
    grid = out / f"grid-nice{niceness if niceness is not None else 'default'}"
    command = [sys.executable, "-m", "agents.apps.reproduce", "--tasks", TASK, "--methods", "ppo,ipd", "--members", "1",
               "--timesteps", str(timesteps), "--preset", "default", "--eval-episodes", "1", "--num-cpus", "2",
               "--refresh", "5", "--out", str(grid)]
    subprocess.run(command, check=True, capture_output=True, env=env)
    return [_rate(grid / TASK / method / "metrics.csv") for method in ("ppo", "ipd")]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--timesteps", type=int, default=61440, help="steps per run (default: 30 iterations)")
    parser.add_argument("--out", type=Path, default=Path("/tmp/grid-speed"), help="scratch folder (emptied first)")
    parser.add_argument("--niceness", nargs="*", default=[None],
                        help="RAY_worker_niceness values to time the grid at ('default': Ray's own)")
    args = parser.parse_args()
    niceness = [None if n in (None, "default") else n for n in args.niceness]
    shutil.rmtree(args.out, ignore_errors=True)
    args.out.mkdir(parents=True)
    print(f"# grid_speed: {platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}, "
          f"{time.strftime('%Y-%m-%d %H:%M')}, {args.timesteps} steps per run, {TASK}, --preset default")
    one = alone(args.out, args.timesteps)
    print("| setting | steps/s per population | / one alone | sum / (2 x one alone) |")
    print("|---|---:|---:|---:|")
    print(f"| one population alone | {one:.0f} | 1.00 | |")
    rows = [("two plain processes side by side", plain_pair(args.out, args.timesteps))]
    for n in niceness:
        rows.append((f"grid of two on Ray, RAY_worker_niceness={'Ray default' if n is None else n}",
                     grid_pair(args.out, args.timesteps, n)))
    for name, rates in rows:
        each = " / ".join(f"{r:.0f}" for r in rates)
        ratios = " / ".join(f"{r / one:.2f}" for r in rates)
        print(f"| {name} | {each} | {ratios} | {sum(rates) / (2 * one):.2f} |")


if __name__ == "__main__":
    main()
