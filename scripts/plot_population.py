"""Plot population runs: return against uniqueness (the paper's Fig. 3) and learning curves.

    .venv/bin/python scripts/plot_population.py runs/hopper-ppo runs/hopper-ipd

Each run directory is one method (one marker shape and line style); each member has its own
colour, the same in both panels, and is labelled on the scatter. Left: every member at
(uniqueness to the rest of its population, deterministic evaluation return), with the
constraint's threshold r0 as a vertical line for the methods that use one. Right: each
member's training return per PPO iteration. The figure goes to ``population.png`` in the
first run's directory unless ``--out`` says otherwise.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, NoReturn

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from ipd_zoo.store.atomic import atomic_write_bytes  # noqa: E402

MARKERS = "osD^vP*X"
LINESTYLES = ("-", "--", ":", "-.")


def _fail(message: str) -> NoReturn:
    print(f"plot_population.py: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def _read_run(run: Path) -> tuple[dict[str, Any], list[dict[str, str]]]:
    """The run's summary and metrics rows, or a one-line error naming what is missing."""
    if not run.is_dir():
        _fail(f"{run} is not a directory (expected a run directory with summary.json)")
    summary_path = run / "summary.json"
    if not summary_path.is_file():
        hint = ""
        if (run.parent / "summary.json").is_file():
            hint = f"; did you mean {run.parent}?"
        _fail(f"{run} has no summary.json: not a finished run directory{hint}")
    try:
        summary = json.loads(summary_path.read_text())
        missing = [key for key in ("env", "method", "members") if key not in summary]
    except (json.JSONDecodeError, TypeError) as exc:
        _fail(f"{summary_path} is not readable JSON ({exc})")
    if missing:
        _fail(f"{summary_path} is not a run summary: it lacks {', '.join(missing)}")
    rows: list[dict[str, str]] = []
    if (run / "metrics.csv").is_file():
        with open(run / "metrics.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
    return summary, rows


def _float(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the usage itself is in --help)."""

    def error(self, message: str) -> NoReturn:
        _fail(message)


def main() -> None:
    parser = _Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="run directories (each with summary.json and metrics.csv)")
    parser.add_argument("--out", type=Path, default=None,
                        help="PNG to write (default: population.png in the first run's directory)")
    parser.add_argument("--uniqueness", choices=("min", "mean"), default="min",
                        help="x axis: uniqueness to the nearest other member (min) or the mean over them")
    args = parser.parse_args()

    runs = [(run, *_read_run(run)) for run in args.runs]
    envs = sorted({summary["env"] for _, summary, _ in runs})
    if len(envs) > 1:
        _fail(f"the runs are of different tasks ({', '.join(envs)}): plot one task at a time")
    out = args.out if args.out is not None else args.runs[0] / "population.png"

    fig, (scatter, curves) = plt.subplots(1, 2, figsize=(13, 4.8))
    member_colors = plt.get_cmap("tab10")
    thresholds_drawn: set[float] = set()
    for n, (run, summary, rows) in enumerate(runs):
        marker, style = MARKERS[n % len(MARKERS)], LINESTYLES[n % len(LINESTYLES)]
        method = str(summary["method"]).upper()
        run_label = f"{method} ({run.name})"
        # The legend shows the run's marker in grey: colours belong to members.
        scatter.scatter([], [], color="lightgrey", marker=marker, s=55, edgecolors="black", linewidths=0.5,
                        label=run_label)
        for m in summary["members"]:
            x, y = m.get(f"uniqueness_{args.uniqueness}"), m.get("eval_return_mean")
            if x is None or y is None:
                continue
            color = member_colors(int(m["index"]) % 10)
            scatter.scatter([x], [y], color=color, marker=marker, s=55, edgecolors="black", linewidths=0.5)
            scatter.annotate(f"m{m['index']}", (x, y), textcoords="offset points", xytext=(5, 4), fontsize=8,
                             color=color)
        threshold = summary.get("threshold")
        if summary["method"] != "ppo" and isinstance(threshold, (int, float)) and threshold not in thresholds_drawn:
            thresholds_drawn.add(threshold)
            scatter.axvline(threshold, color="grey", ls=style, lw=1, label=f"r0 = {threshold:g} ({method})")
        for member in sorted({r["member"] for r in rows}, key=int):
            mine = [r for r in rows if r["member"] == member and math.isfinite(_float(r["episode_return_mean"]))]
            curves.plot(
                [int(r["global_step"]) for r in mine],
                [_float(r["episode_return_mean"]) for r in mine],
                color=member_colors(int(member) % 10),
                ls=style,
                lw=1.2,
                label=f"m{member} {method}",
            )
    scatter.set_xlabel(f"uniqueness ({args.uniqueness} D^rho to the other members)")
    scatter.set_ylabel("evaluation return (deterministic episodes)")
    scatter.set_title(f"{envs[0]}: performance vs uniqueness")
    scatter.legend(fontsize=8)
    curves.set_xlabel("environment steps (per member)")
    curves.set_ylabel("training episode return")
    curves.set_title("learning curves (colour: member, line style: run)")
    if curves.get_lines():
        curves.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, buffer.getvalue())
    print(f"written {out}")


if __name__ == "__main__":
    main()
