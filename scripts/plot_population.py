"""Plot population runs: return against uniqueness (the paper's Fig. 3) and learning curves.

    .venv/bin/python scripts/plot_population.py runs/hopper-ppo runs/hopper-ipd --out hopper.png

Each run directory is one method; every member is a point at (uniqueness to the rest of its
population, deterministic evaluation return). The right panel shows each member's training
return per PPO iteration.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="run directories (with summary.json)")
    parser.add_argument("--out", type=Path, default=Path("population.png"))
    parser.add_argument("--uniqueness", choices=("min", "mean"), default="min", help="to the nearest member, or mean over members")
    args = parser.parse_args()

    fig, (scatter, curves) = plt.subplots(1, 2, figsize=(12, 4.5))
    for n, run in enumerate(args.runs):
        summary = json.loads((run / "summary.json").read_text())
        color = f"C{n}"
        label = f"{summary['method'].upper()} ({run.name})"
        xs = [m[f"uniqueness_{args.uniqueness}"] for m in summary["members"]]
        ys = [m["eval_return_mean"] for m in summary["members"]]
        points = [(x, y) for x, y in zip(xs, ys) if x is not None and y is not None]
        if points:
            scatter.scatter(*zip(*points), color=color, label=label, s=40)
        with open(run / "metrics.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        for member in sorted({r["member"] for r in rows}, key=int):
            mine = [r for r in rows if r["member"] == member and r["episode_return_mean"] != "nan"]
            curves.plot(
                [int(r["global_step"]) for r in mine],
                [float(r["episode_return_mean"]) for r in mine],
                color=color,
                alpha=0.7,
                lw=1,
                label=label if member == "0" else None,
            )
        env = summary["env"]
    scatter.set_xlabel(f"uniqueness ({args.uniqueness} D^rho to the other members)")
    scatter.set_ylabel("evaluation return (10 deterministic episodes)")
    scatter.set_title(f"{env}: performance vs uniqueness")
    scatter.legend()
    curves.set_xlabel("environment steps (per member)")
    curves.set_ylabel("training episode return")
    curves.set_title("learning curves")
    curves.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"written {args.out}")


if __name__ == "__main__":
    main()
