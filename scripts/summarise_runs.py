"""Markdown table of finished population runs (for benchmarks/RESULTS.md).

For each run directory: per-member deterministic evaluation return (10 episodes), the
training return at the end (mean of the last 5 PPO iterations' finished episodes), the
population mean, its mean pairwise uniqueness, and the training wall-clock.

    .venv/bin/python scripts/summarise_runs.py runs/quality/hopper runs/quality/walker ...
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from statistics import mean, pstdev


def last_training_return(metrics: Path, member: int, last: int = 5) -> float:
    with open(metrics, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if int(r["member"]) == member]
    values = [float(r["episode_return_mean"]) for r in rows[-last:]]
    values = [v for v in values if math.isfinite(v)]
    return mean(values) if values else math.nan


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    args = parser.parse_args()
    print("| run | task | method | steps/member | eval return per member | eval mean ± std | "
          "train return (last 5 it.) mean | mean pairwise U | wall s/member |")
    print("|---|---|---|---:|---|---:|---:|---:|---:|")
    for run in args.runs:
        summary = json.loads((run / "summary.json").read_text())
        members = summary["members"]
        evals = [m["eval_return_mean"] for m in members]
        train = [last_training_return(run / "metrics.csv", m["index"]) for m in members]
        walls = [m["wall_time_s"] for m in members if m["wall_time_s"] is not None]
        u = summary["population"]["uniqueness_mean"]
        print(
            f"| {run.name} | {summary['env']} | {summary['method']} | {members[0]['steps']} | "
            + ", ".join(f"{e:.0f}" for e in evals)
            + f" | {mean(evals):.0f} ± {pstdev(evals):.0f} | {mean(train):.0f} | "
            + ("-" if u is None else f"{u:.3f}")
            + f" | {mean(walls):.0f} |"
        )


if __name__ == "__main__":
    main()
