"""Command line of ``ipd-plot`` (also ``scripts/plot_population.py``): return against uniqueness and learning curves.

    ipd-plot runs/hopper-ppo runs/hopper-ipd

Each run directory is one method (one marker shape and line style); each member has its own
colour, the same in both panels, and is labelled on the scatter. Left: every member at
(uniqueness to the rest of its population, deterministic evaluation return), with the
constraint's threshold r0 as a vertical line for the methods that use one. Right: each
member's training return per PPO iteration. The figure goes to ``population.png`` in the
first run's directory unless ``--out`` says otherwise (checked before drawing, written
atomically). Needs matplotlib (the ``report`` extra). Bad input is one line on stderr and
exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from typing import Any, NoReturn, Sequence

from .extras import require
from ..runs.run_dir import RunDirectory
from .command import OneLineParser, fail, guarded
from .outputs import OutputError, check_output_file
from ..methods.roles import role

__all__ = ["build_parser", "main"]

PROG = "ipd-plot"


def _fail(message: str) -> NoReturn:
    fail(PROG, message)


def _read_run(run: Path) -> tuple[dict[str, Any], list[dict[str, str]]]:
    """The run's summary and metrics rows, or a one-line error naming what is missing."""
    if not run.is_dir():
        _fail(f"{run} is not a directory (expected a run directory with summary.json)")
    summary_path = RunDirectory(run).summary
    if not summary_path.is_file():
        hint = ""
        if RunDirectory(run.parent).summary.is_file():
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
    if RunDirectory(run).metrics.is_file():
        with open(RunDirectory(run).metrics, newline="") as fh:
            rows = list(csv.DictReader(fh))
    return summary, rows


def _float(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


def build_parser() -> argparse.ArgumentParser:
    """The ``ipd-plot`` argument parser (every flag documented)."""
    parser = OneLineParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="run directories (each with summary.json and metrics.csv)")
    parser.add_argument("--out", type=Path, default=None,
                        help="PNG to write (default: population.png in the first run's directory)")
    parser.add_argument("--uniqueness", choices=("min", "mean"), default="min",
                        help="x axis: uniqueness to the nearest other member (min) or the mean over them")
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    """Run ``ipd-plot``; exits with status 2 and a one-line message on bad input.

    :param argv: the arguments (default: ``sys.argv[1:]``).
    """
    args = build_parser().parse_args(argv)
    require(PROG, "report", "matplotlib")
    runs = [(run, *_read_run(run)) for run in args.runs]
    envs = sorted({summary["env"] for _, summary, _ in runs})
    if len(envs) > 1:
        _fail(f"the runs are of different tasks ({', '.join(envs)}): plot one task at a time")
    out = args.out if args.out is not None else args.runs[0] / "population.png"
    try:
        check_output_file(out, "--out" if args.out is not None else "figure")
    except OutputError as exc:
        _fail(str(exc))
    with guarded(PROG):
        _plot(runs, envs[0], args.uniqueness, out)
    print(f"written {out}")


def _plot(runs: list, env: str, uniqueness: str, out: Path) -> None:
    """The runs' numbers as :func:`~agents.reporting.figures.population_overview` draws them, written to ``out``."""
    import numpy as np

    from ..reporting import figures  # matplotlib: only when drawing (--help needs none)

    drawn = []
    for run, summary, rows in runs:
        method = str(summary["method"])
        members = summary["members"]
        threshold = summary.get("threshold")
        curves = {}
        for index in sorted({int(r["member"]) for r in rows}):
            mine = [r for r in rows if int(r["member"]) == index and math.isfinite(_float(r["episode_return_mean"]))]
            steps = np.array([int(r["global_step"]) for r in mine], dtype=float)
            curves[index] = figures.MemberCurve(label=f"m{index} {method.upper()}", steps=steps,
                                                returns=np.array([_float(r["episode_return_mean"]) for r in mine]),
                                                early_ratio=np.full(len(mine), np.nan))
        drawn.append(figures.RunPoints(
            label=f"{method.upper()} ({run.name})",
            threshold=float(threshold) if role(method) != "baseline" and isinstance(threshold, (int, float)) else None,
            indices=[int(m["index"]) for m in members],
            uniqueness=[m.get(f"uniqueness_{uniqueness}") for m in members],
            returns=[m.get("eval_return_mean") for m in members],
            curves=curves,
        ))
    out.parent.mkdir(parents=True, exist_ok=True)
    figures.population_overview(drawn, out, task=env, uniqueness=uniqueness)


if __name__ == "__main__":
    main()
