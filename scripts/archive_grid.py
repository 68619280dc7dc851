"""Copy what a finished grid's report needs into the repository: ``grid.json`` and, for every
population run under it, its settings, ``summary.json``, ``metrics.csv``, missed attempts and the
population store (policies, manifests, state samples), but no checkpoints, TensorBoard logs or
evaluation files. ``ipd-report`` then regenerates the report from the copy alone: it evaluates
each member again, with the same seed, where the evaluation file is missing.

    python scripts/archive_grid.py /work/runs/paper-hopper benchmarks/data/repro/hopper-paper

The destination must not exist yet, or must be an earlier archive (it holds the marker file
``ARCHIVE``; it is then replaced, once the new copy is whole); it may not be the grid itself, lie
inside it or hold it. A population without ``summary.json`` (not finished), whose summary does
not list every member of its store, or that a training run holds (its lock) is refused.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

from agents.runs.locks import DirectoryLock, LockedError
from agents.runs.run_dir import ATTEMPTS, AUTO_THRESHOLD, METRICS, SETTINGS, STORE, SUMMARY

#: Marks a folder as an archive this script wrote (only such a folder is ever replaced).
MARKER = "ARCHIVE"

GRID_FILES = ("grid.json",)
RUN_FILES = (SETTINGS, SUMMARY, METRICS, AUTO_THRESHOLD)


def population_runs(grid: Path) -> tuple[list[Path], list[Path]]:
    """Every run directory under ``grid`` (a folder with ``run_config.json``), and every link to
    one (a sweep cell's ``ppo``, which is the task's baseline run), in sorted order."""
    runs, links = [], []
    for folder, subfolders, files in os.walk(grid):
        here = Path(folder)
        if SETTINGS in files:
            runs.append(here)
            subfolders[:] = []  # a run holds no further runs
            continue
        links += [here / sub for sub in subfolders if (here / sub).is_symlink()]
    return sorted(runs), sorted(links)


def archive(grid: Path, dest: Path) -> list[Path]:
    """Copy the grid; returns the run directories copied.

    :raises SystemExit: no runs, an unfinished run, or a destination that is not an archive of this grid.
    """
    runs, links = population_runs(grid)
    if not runs:
        raise SystemExit(f"{grid}: no population runs (no {SETTINGS} under it)")
    source, target = grid.resolve(), dest.resolve()
    if target == source or target.is_relative_to(source) or source.is_relative_to(target):
        raise SystemExit(f"{dest}: the archive may not be the grid, lie inside it or hold it")
    if dest.exists() and not (dest / MARKER).is_file():
        raise SystemExit(f"{dest} exists and is not an archive this script wrote (no {MARKER} file); pick another folder")
    for run in runs:
        if not (run / SUMMARY).is_file():
            raise SystemExit(f"{run}: no {SUMMARY}: the population has not finished; archive the grid when it has")
        listed = len(json.loads((run / SUMMARY).read_text()).get("members", []))
        stored = len(list((run / STORE / "members").glob("member_*"))) if (run / STORE).is_dir() else listed
        if listed != stored:
            raise SystemExit(f"{run}: {SUMMARY} lists {listed} members, its store holds {stored}: still training?")
    staging = dest.with_name(dest.name + ".partial")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    for name in GRID_FILES:
        if (grid / name).is_file():
            shutil.copy2(grid / name, staging / name)
    (staging / MARKER).write_text(f"archived by scripts/archive_grid.py from {grid}\n")
    for run in runs:
        copy = staging / run.relative_to(grid)
        copy.mkdir(parents=True, exist_ok=True)
        lock = DirectoryLock(run, what="population run")
        try:  # no training run may write it while it is copied
            lock.acquire(orphan_wait_s=0)
        except LockedError as exc:
            shutil.rmtree(staging, ignore_errors=True)
            raise SystemExit(f"{run}: {exc}") from None
        try:
            for name in RUN_FILES:
                if (run / name).is_file():
                    shutil.copy2(run / name, copy / name)
            for folder in (STORE, ATTEMPTS):
                if (run / folder).is_dir():
                    shutil.copytree(run / folder, copy / folder, ignore=shutil.ignore_patterns(".lock", ".tmp-*"))
        finally:
            lock.release()
    for link in links:  # again a link, relative, so the archive reads as the grid did wherever it lies
        target = link.resolve()
        if not target.is_relative_to(grid.resolve()):
            raise SystemExit(f"{link} points outside the grid ({target}): cannot archive it")
        linked = staging / link.relative_to(grid)
        linked.parent.mkdir(parents=True, exist_ok=True)
        linked.symlink_to(os.path.relpath(staging / target.relative_to(grid.resolve()), linked.parent))
    # the copy is whole before it replaces an earlier one
    if dest.exists():
        shutil.rmtree(dest)
    staging.rename(dest)
    return runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("grid", type=Path, help="the grid's --out folder")
    parser.add_argument("dest", type=Path, help="where the archive goes, e.g. benchmarks/data/repro/<name>")
    args = parser.parse_args()
    runs = archive(args.grid, args.dest)
    size = sum(f.stat().st_size for f in args.dest.rglob("*") if f.is_file())
    print(f"{len(runs)} population runs copied to {args.dest} ({size / 2**20:.1f} MiB)")


if __name__ == "__main__":
    sys.exit(main())
