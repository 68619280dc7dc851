"""Command line of ``ipd-summarise`` (also ``scripts/summarise_runs.py``): a Markdown table of finished runs.

    ipd-summarise runs/quality/hopper runs/quality/walker ...

For each run directory: per-member deterministic evaluation return, the training return at the
end (mean of the last 5 PPO iterations' finished episodes), the population mean, its mean
pairwise uniqueness, and the training wall-clock. Every run is read before the table is
printed, so a missing or unfinished run is one line on stderr (exit status 2) and no table.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from statistics import mean, pstdev
from typing import Any, NoReturn, Sequence

from .command import OneLineParser, fail
from ..runs.run_dir import RunDirectory

__all__ = ["build_parser", "last_training_return", "main"]

PROG = "ipd-summarise"


def _fail(message: str) -> NoReturn:
    fail(PROG, message)


def last_training_return(metrics: Path, member: int, last: int = 5) -> float:
    """Mean finished-episode return of ``member``'s last ``last`` PPO iterations in ``metrics`` (NaN: none).

    :param metrics: a run's ``metrics.csv``.
    :param member: the member's index.
    :param last: how many of its final iterations to average.
    """
    with open(metrics, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if int(r["member"]) == member]
    values = [float(r["episode_return_mean"]) for r in rows[-last:]]
    values = [v for v in values if math.isfinite(v)]
    return mean(values) if values else math.nan


def _row(run: Path) -> str:
    """The table row of ``run``, or a one-line error naming what is missing or malformed."""
    if not run.is_dir():
        _fail(f"{run} is not a directory (expected a finished run directory with summary.json)")
    summary_path = RunDirectory(run).summary
    if not summary_path.is_file():
        _fail(f"{run} has no summary.json: not a finished run directory")
    try:
        summary: dict[str, Any] = json.loads(summary_path.read_text())
        members = summary["members"]
        evals = [m["eval_return_mean"] for m in members]
        metrics = RunDirectory(run).metrics
        train = [last_training_return(metrics, m["index"]) for m in members] if metrics.is_file() else [math.nan]
        walls = [m["wall_time_s"] for m in members if m["wall_time_s"] is not None]
        u = summary["population"]["uniqueness_mean"]
        steps, env, method = members[0]["steps"], summary["env"], summary["method"]
    except (json.JSONDecodeError, KeyError, IndexError, TypeError, ValueError) as exc:
        _fail(f"{summary_path} is not a finished run's summary ({type(exc).__name__}: {exc})")
    return (
        f"| {run.name} | {env} | {method} | {steps} | "
        + ", ".join(f"{e:.0f}" for e in evals)
        + f" | {mean(evals):.0f} ± {pstdev(evals):.0f} | {mean(train):.0f} | "
        + ("-" if u is None else f"{u:.3f}")
        + f" | {mean(walls) if walls else math.nan:.0f} |"
    )


def build_parser() -> argparse.ArgumentParser:
    """The ``ipd-summarise`` argument parser."""
    parser = OneLineParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="finished run directories (each with summary.json)")
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    """Print the table; exits with status 2 and a one-line message on a missing or unfinished run.

    :param argv: the arguments (default: ``sys.argv[1:]``).
    """
    args = build_parser().parse_args(argv)
    rows = [_row(run) for run in args.runs]  # all read first: an error leaves no half table on stdout
    print("| run | task | method | steps/member | eval return per member | eval mean ± std | "
          "train return (last 5 it.) mean | mean pairwise U | wall s/member |")
    print("|---|---|---|---:|---|---:|---:|---:|---:|")
    for row in rows:
        print(row)


if __name__ == "__main__":
    main()
