"""Compare two ``metrics.csv`` files row by row, ignoring the wall-clock columns.

Exits 0 when every other value is identical (as text, the way the run wrote it), 1 naming
the first differing row and column otherwise (2 for an unreadable file). Use it to check
that a change of code left a seeded run's results unchanged:

    .venv/bin/python scripts/compare_metrics.py runs/before/metrics.csv runs/after/metrics.csv

Given two run directories instead, it compares their ``metrics.csv`` and then each member's
evaluation figures in ``summary.json`` (return, uniqueness, selected iteration).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Sequence

#: Columns that measure time, not results: they differ from run to run.
TIMING_COLUMNS = frozenset({"sps", "sample_time_s", "update_time_s", "wall_time_s"})


def read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """The header and rows of a CSV file.

    :param path: the file.
    """
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        return list(reader.fieldnames or []), list(reader)


def first_difference(old: Path, new: Path, ignore: frozenset[str] = TIMING_COLUMNS) -> str | None:
    """A sentence naming the first difference between the two files, or ``None`` if they agree.

    :param old: the reference file.
    :param new: the file to check.
    :param ignore: columns left out of the comparison.
    """
    old_fields, old_rows = read_rows(old)
    new_fields, new_rows = read_rows(new)
    if [f for f in old_fields if f not in ignore] != [f for f in new_fields if f not in ignore]:
        return f"the columns differ: {old_fields} vs {new_fields}"
    for number, (a, b) in enumerate(zip(old_rows, new_rows), start=1):
        for column in old_fields:
            if column not in ignore and a.get(column) != b.get(column):
                where = f"row {number} (member {a.get('member')}, iteration {a.get('iteration')})"
                return f"{where}, column {column}: {a.get(column)!r} vs {b.get(column)!r}"
    if len(old_rows) != len(new_rows):
        return f"{len(old_rows)} rows vs {len(new_rows)} rows"
    return None


#: Per-member figures of ``summary.json`` that a code change must leave as they were.
SUMMARY_FIGURES = (
    "eval_return_mean",
    "eval_return_std",
    "uniqueness_min",
    "uniqueness_mean",
    "uniqueness_nearest_earlier",
    "early_ratio",
    "selected_iteration",
    "steps",
    "seed",
)


def first_summary_difference(old: Path, new: Path) -> str | None:
    """A sentence naming the first member figure that differs between two ``summary.json``, or ``None``.

    :param old: the reference summary.
    :param new: the summary to check.
    """
    old_members = json.loads(old.read_text())["members"]
    new_members = json.loads(new.read_text())["members"]
    if len(old_members) != len(new_members):
        return f"{len(old_members)} members vs {len(new_members)} members"
    for a, b in zip(old_members, new_members):
        for figure in SUMMARY_FIGURES:
            if a.get(figure) != b.get(figure):
                return f"summary, member {a.get('index')}, {figure}: {a.get(figure)!r} vs {b.get(figure)!r}"
    return None


def compare(old: Path, new: Path) -> str | None:
    """The first difference between two metrics files, or two run directories (metrics, then summary)."""
    if old.is_dir() and new.is_dir():
        return first_difference(old / "metrics.csv", new / "metrics.csv") or first_summary_difference(
            old / "summary.json", new / "summary.json"
        )
    return first_difference(old, new)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("old", type=Path, help="reference metrics.csv (or run directory)")
    parser.add_argument("new", type=Path, help="metrics.csv (or run directory) to check against it")
    args = parser.parse_args(argv)
    try:
        difference = compare(args.old, args.new)
    except (OSError, KeyError, json.JSONDecodeError) as exc:
        print(f"compare_metrics: error: {exc}", file=sys.stderr)
        return 2
    if difference is None:
        print(f"identical apart from timing columns: {args.old} and {args.new}")
        return 0
    print(f"differ: {difference}")
    return 1


if __name__ == "__main__":
    sys.exit(main())
