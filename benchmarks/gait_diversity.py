"""Gait diversity of every population in one or more reports, from their ``members.csv``.

``ipd-report`` now gives each population's gait uniqueness (the distance between members' gait
descriptors, each descriptor divided by its spread over all the task's members,
:mod:`agents.evaluation.gait_distance`) with its ratio to PPO's. Reports written before that hold
the descriptors in ``members.csv`` but not the figure; this computes it from them, exactly as the
report does, so old and new reports can be read side by side:

    python benchmarks/gait_diversity.py benchmarks/reproduction/hopper-state-wsr \\
        benchmarks/reproduction/hopper-state-uc/lagrangian-new-defaults

Each row: a report's population, each member's gait distance to the nearest other member of its
own population (Definition 2's min form), their mean, and the ratio to the same report's PPO with a
percentile-bootstrap 95 % interval (both populations resampled, seed 0) and the verdict, by the
report's rules (a population of one member has no figure; no verdict below
:data:`~agents.reporting.verdicts.MIN_VERDICT_MEMBERS` members). A task without gait descriptors
(not a MuJoCo walker), or whose members' descriptors give no distance, is skipped with a line on
standard error; the other tasks are still reported.
"""

from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.evaluation.gait import descriptor_names  # noqa: E402
from agents.evaluation.gait_distance import gait_distance_matrix  # noqa: E402
from agents.evaluation.state_distance import nearest_and_mean  # noqa: E402
from agents.reporting.intervals import Interval, bootstrap_ratio_interval, verdict  # noqa: E402
from agents.reporting.verdicts import MIN_VERDICT_MEMBERS  # noqa: E402

BASELINE = "ppo"


@dataclass(frozen=True)
class Row:
    """One population of one task of a report."""

    report: Path
    task: str
    method: str
    nearest: np.ndarray  #: each member's gait distance to the nearest other member of its population
    ratio: Interval | None  #: mean over PPO's (None: PPO itself, or no PPO in the report)
    left_out: tuple[str, ...]  #: descriptors the distance could not use

    @property
    def verdict(self) -> str:
        if self.ratio is None or len(self.nearest) < MIN_VERDICT_MEMBERS:
            return ""
        return str(verdict(self.ratio, 1.0))


def _number(text: str | None) -> float | None:
    return float(text) if text not in (None, "") else None


def report_rows(report: Path) -> list[Row]:
    """One row per task and population of a report (PPO first), as the module's text says."""
    with open(report / "members.csv", newline="") as fh:
        members = list(csv.DictReader(fh))
    if not members:
        raise ValueError(f"{report / 'members.csv'} lists no members")
    rows: list[Row] = []
    for task in dict.fromkeys(m["task"] for m in members):
        mine = [m for m in members if m["task"] == task]
        try:
            names = descriptor_names(task)
        except ValueError as exc:  # not a task with a foot table
            print(f"{report}: {task} skipped: {exc}", file=sys.stderr)
            continue
        missing = [n for n in names if n not in mine[0]]
        if missing:
            raise ValueError(f"{report / 'members.csv'} has no gait descriptors {', '.join(missing)} for {task}")
        gait = gait_distance_matrix([{n: _number(m[n]) for n in names} for m in mine])
        if gait is None:
            print(f"{report}: {task} skipped: its members' gait descriptors give no distance", file=sys.stderr)
            continue
        methods = [m["method"] for m in mine]
        nearest: dict[str, list[float]] = {}
        for i, method in enumerate(methods):
            low, _ = nearest_and_mean(gait.distances, i, [j for j, other in enumerate(methods) if other == method])
            if np.isfinite(low):  # a population of one member has no nearest member
                nearest.setdefault(method, []).append(low)
        ppo = nearest.get(BASELINE)
        for method in sorted(nearest, key=lambda m: m != BASELINE):
            values = np.asarray(nearest[method])
            ratio = (bootstrap_ratio_interval(values, ppo, seed=0)
                     if method != BASELINE and ppo is not None and sum(ppo) > 0 else None)
            rows.append(Row(report, task, method, values, ratio, gait.left_out))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("reports", nargs="+", type=Path, help="report folders (each holding members.csv)")
    args = parser.parse_args(argv)
    print("gait uniqueness, min form: each member's standardised gait-descriptor distance to the nearest other "
          "member of its population\n")
    print("| report | task | method | per member | mean | / PPO [95 %] | verdict |")
    print("|---|---|---|---|---|---|---|")
    for report in args.reports:
        for r in report_rows(report):
            per = " ".join(f"{v:.2f}" for v in r.nearest)
            ratio = "1" if r.method == BASELINE else (str(r.ratio) if r.ratio is not None else "")
            print(f"| {r.report} | {r.task} | {r.method} | {per} | {r.nearest.mean():.3f} | {ratio} | {r.verdict} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
