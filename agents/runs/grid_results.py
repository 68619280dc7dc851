"""Reading a grid of population runs: ``RUN_DIR/<task>/<method>/`` (one run directory each).

Each population directory is a run directory of :func:`agents.train_population` (see
:mod:`agents.runs.run_dir`). :func:`load_grid` finds them, checks that each sits where it
belongs (a known method name, the task it was trained on), and reads what a report needs:
``summary.json``, ``run_config.json``, ``metrics.csv`` and the evaluation states.
Problems are :class:`GridResultsError`, one line naming the directory at fault.
"""

from __future__ import annotations

import csv
import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..methods import METHODS
from ..methods.roles import BASELINE
from .grid_layout import GRID_FILE
from .run_dir import SETTINGS, SUMMARY, RunDirectory

__all__ = ["GridResultsError", "PopulationRuns", "GridResults", "load_grid", "BASELINE", "finite"]

#: A directory is a population run when it holds one of these.
_RUN_MARKERS = (SUMMARY, SETTINGS)


class GridResultsError(ValueError):
    """The run directory cannot be reported on; the message is one line naming the problem."""


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise GridResultsError(f"{path} is not readable JSON ({str(exc).splitlines()[0]})") from None


def _is_run(path: Path) -> bool:
    return path.is_dir() and any((path / name).is_file() for name in _RUN_MARKERS)


@dataclass
class PopulationRuns:
    """One population of the grid: its files, read once."""

    task: str
    method: str
    path: Path
    summary: dict[str, Any]
    config: dict[str, Any]
    #: ``metrics.csv`` rows by member index, in iteration order
    rows: dict[int, list[dict[str, str]]] = field(default_factory=dict)

    @property
    def members(self) -> list[dict[str, Any]]:
        """The members' rows of ``summary.json``, in index order."""
        return sorted(self.summary.get("members", []), key=lambda m: int(m["index"]))

    @property
    def label(self) -> str:
        return f"{self.task}/{self.method}"

    def member_rows(self, index: int) -> list[dict[str, str]]:
        """The member's ``metrics.csv`` rows (a one-line error if it has none).

        :param index: the member's index.
        """
        rows = self.rows.get(int(index))
        if not rows:
            raise GridResultsError(f"{self.path / 'metrics.csv'} has no rows for member {index}")
        return rows

    def states(self, name: str) -> np.ndarray:
        """The states the member visited in its deterministic evaluation (``eval/<name>.npz``).

        :param name: the member's name, e.g. ``member_000``.
        """
        path = RunDirectory(self.path).evaluation(name)
        try:
            with np.load(path, allow_pickle=False) as data:
                return np.asarray(data["states"], dtype=np.float64)
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:  # truncated: BadZipFile
            raise GridResultsError(f"cannot read the evaluation states of {name} from {path} ({exc})") from None

    def policies(self) -> list[Any]:
        """The members' frozen policies, from the population store, in index order."""
        return [m.policy for m in self.store_members()]

    def store(self) -> Any:
        """The run's population store (:class:`ipd_zoo.Population`), opened to read."""
        from ipd_zoo import Population, PopulationError

        try:
            return Population(RunDirectory(self.path).store, create=False)
        except PopulationError as exc:
            raise GridResultsError(str(exc)) from None

    def store_members(self, store: Any = None) -> list[Any]:
        """The store's members (:class:`ipd_zoo.Member`), in index order.

        :param store: the run's store if already open (else it is opened).
        """
        store = self.store() if store is None else store
        members = sorted(store.members(), key=lambda m: m.index)
        wanted = [m["name"] for m in self.members]
        if [m.name for m in members] != wanted:
            raise GridResultsError(f"{store.path} holds members {[m.name for m in members]}, summary.json lists {wanted}")
        return members

    def setting(self, name: str, default: Any = None) -> Any:
        """A setting of the run (``run_config.json``, else the summary's copy of it).

        :param name: a :class:`~agents.training.PopulationConfig` field name.
        :param default: when neither file has it.
        """
        return self.config.get(name, self.summary.get("config", {}).get(name, default))

    @property
    def steps_per_member(self) -> int | None:
        """Environment steps each member trained for (the members' own count, else the setting)."""
        steps = {m.get("steps") for m in self.members} - {None}
        if len(steps) == 1:
            return int(steps.pop())
        if steps:  # unequal (should not happen in one run): the largest is the budget
            return int(max(steps))
        value = self.setting("timesteps")
        return int(value) if value is not None else None


@dataclass
class GridResults:
    """Every population of a grid run, by task then method (methods in :data:`agents.METHODS` order)."""

    path: Path
    populations: dict[str, dict[str, PopulationRuns]]
    spec: dict[str, Any] | None  #: ``grid.json``, if the grid runner wrote one
    skipped: list[str]  #: population directories left out (unfinished), one note each

    @property
    def tasks(self) -> list[str]:
        return list(self.populations)

    def baseline(self, task: str) -> PopulationRuns | None:
        """The task's plain-PPO population (``None`` if the grid has none).

        :param task: the task's directory name.
        """
        return self.populations[task].get(BASELINE)

    def all(self) -> list[PopulationRuns]:
        """Every population, task by task."""
        return [p for by_method in self.populations.values() for p in by_method.values()]


def _read_metrics(path: Path) -> dict[int, list[dict[str, str]]]:
    if not path.is_file():
        return {}
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    by_member: dict[int, list[dict[str, str]]] = {}
    for row in rows:
        try:
            by_member.setdefault(int(row["member"]), []).append(row)
        except (KeyError, TypeError, ValueError):
            raise GridResultsError(f"{path} is not a metrics log (a row without a member index: {row})") from None
    for member_rows in by_member.values():
        member_rows.sort(key=lambda r: int(float(r["iteration"])))
    return by_member


def _load_population(path: Path, task: str, method: str) -> PopulationRuns:
    files = RunDirectory(path)
    summary = _read_json(files.summary)
    if not isinstance(summary, dict) or "members" not in summary:
        raise GridResultsError(f"{path / 'summary.json'} is not a run summary (no members)")
    config = _read_json(files.settings) if files.settings.is_file() else {}
    trained_on = summary.get("env") or config.get("env")
    if trained_on != task:
        role = "the baseline (plain-PPO) population" if method == BASELINE else "the population"
        raise GridResultsError(f"{path}: {role} was trained on {trained_on}, not {task} (the task of its directory)")
    recorded = summary.get("method") or config.get("method")
    if recorded != method:
        raise GridResultsError(f"{path}: the population was trained with method {recorded!r}, not {method!r} (its directory)")
    return PopulationRuns(task, method, path, summary, config, _read_metrics(files.metrics))


def load_grid(run_dir: Path | str) -> GridResults:
    """Find and read every population under ``run_dir``.

    :param run_dir: the grid directory, ``RUN_DIR/<task>/<method>/``.
    :raises GridResultsError: no populations, a method directory with an unknown name, or a
        population trained on another task than its directory's (one line each).
    """
    root = Path(run_dir)
    if not root.is_dir():
        raise GridResultsError(f"{root} is not a directory (expected a grid run directory RUN_DIR/<task>/<method>/)")
    if _is_run(root):
        raise GridResultsError(f"{root} is one population's run directory; pass the grid directory {root.parent.parent}")
    if any(_is_run(sub) for sub in root.iterdir()):
        raise GridResultsError(f"{root} holds population runs directly; pass the grid directory above it ({root.parent})")
    spec_path = root / GRID_FILE
    spec = _read_json(spec_path) if spec_path.is_file() else None
    populations: dict[str, dict[str, PopulationRuns]] = {}
    skipped: list[str] = []
    for task_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        runs = sorted(p for p in task_dir.iterdir() if _is_run(p))
        if not runs:
            continue  # not a task directory (a report folder, logs...)
        unknown = [p.name for p in runs if p.name not in METHODS]
        if unknown:
            raise GridResultsError(
                f"{task_dir / unknown[0]}: unknown method directory {unknown[0]!r} (expected one of {', '.join(METHODS)})"
            )
        found = {}
        for run in runs:
            if not RunDirectory(run).summary.is_file():
                skipped.append(f"{run} has no summary.json yet (unfinished): left out")
                continue
            found[run.name] = _load_population(run, task_dir.name, run.name)
        if found:
            populations[task_dir.name] = {m: found[m] for m in METHODS if m in found}
    if not populations:
        raise GridResultsError(f"{root} holds no finished populations (expected {root}/<task>/<method>/summary.json)")
    return GridResults(root, populations, spec, skipped)


def finite(x: Any) -> bool:
    """Whether ``x`` is a finite number (``None``, NaN and text are not)."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
