"""The report of a sweep (r0 x tS): a report per cell, then the cells side by side.

    ipd-report runs/sweep --out runs/sweep/report

For a grid whose ``grid.json`` lists a sweep (``ipd-reproduce --threshold 0.6,1.0
--start-step 20,100``), every cell ``OUT/<cell>`` reads as a grid of its own (its methods with
peers and a link to the task's PPO population), so each gets the full report
(:func:`agents.reporting.report.write_report`) in ``REPORT/<cell>/``. From those reports'
``comparisons.csv`` and ``table1.csv`` this module writes:

* ``sweep.csv``: one row per cell, task and method with peers: r0, tS, the return in both forms
  and the relative uniqueness by state, by gait (each cell's report sets its own gait scale, so
  compare ``gait_div`` between cells with care) and by action, each with its bootstrap 95 % interval,
  against PPO with its interval and verdict; the success rates and the training
  early-termination ratio (how hard the constraint bound);
* ``sweep_<task>.png``: a point per cell, its evaluation return (and, on a second panel, its
  final training return) against its relative state-space diversity (min form, Definition 2),
  both intervals drawn, PPO's own interval as a band;
* ``sweep.md``: the table, and the cell each task's figures support as its default, by the rule
  of :func:`supported_cell`.

A cell, or a method of a cell, that has not finished (no ``summary.json`` yet) is listed as not
reported.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from ipd_zoo.fileio.atomic import atomic_write_bytes

from ..runs.grid_layout import GRID_FILE, sweep_cells
from ..runs.grid_results import BASELINE, GridResultsError

__all__ = ["SWEEP_FIELDS", "SweepRow", "is_sweep", "read_cell", "supported_cell", "sweep_csv", "sweep_markdown",
           "write_sweep_report"]

#: The comparisons a sweep row carries: (column prefix, ``comparisons.csv`` quantity).
_COMPARED = (
    ("eval_return", "eval_return"),
    ("final_return", "final_training_return"),
    ("state_div", "state_uniqueness_min"),
    ("state_div_mean", "state_uniqueness_mean"),
    ("gait_div", "gait_uniqueness_min"),
    ("action_div", "action_uniqueness_min"),
)

#: ``sweep.csv``'s columns, in order.
SWEEP_FIELDS = (
    ["cell", "r0", "tS", "task", "method", "members"]
    + [f"{prefix}{suffix}" for prefix, _ in _COMPARED
       for suffix in ("", "_low", "_high", "_vs_ppo", "_vs_ppo_low", "_vs_ppo_high", "_p", "_verdict")]
    + ["success_project", "success_official", "early_ratio"]
)


@dataclass
class SweepRow:
    """One method with peers in one sweep cell: its figures and how they compare with PPO's."""

    cell: str
    r0: float | str | None
    start_step: int | None
    task: str
    method: str
    members: int
    values: dict[str, Any] = field(default_factory=dict)  #: the ``SWEEP_FIELDS`` past ``members``

    def get(self, key: str) -> Any:
        """A figure by its ``sweep.csv`` column (``None`` where the cell's report has none)."""
        return self.values.get(key)

    def row(self) -> dict[str, Any]:
        """A ``sweep.csv`` row."""
        return {"cell": self.cell, "r0": self.r0, "tS": self.start_step, "task": self.task, "method": self.method,
                "members": self.members, **self.values}


def _grid_spec(root: Path) -> dict[str, Any] | None:
    path = root / GRID_FILE
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise GridResultsError(f"{path}: not a readable grid file ({exc})") from None


def is_sweep(run_dir: Path | str) -> bool:
    """Whether ``run_dir`` is a grid with more than one sweep cell (its ``grid.json`` says so)."""
    spec = _grid_spec(Path(run_dir))
    return bool(spec) and (len(spec.get("thresholds") or ()) > 1 or len(spec.get("start_steps") or ()) > 1)


def _number(text: str | None) -> float | None:
    if text in (None, ""):
        return None
    value = float(text)
    return value if math.isfinite(value) else None


def read_cell(report: Path | str, cell: str, r0: float | str | None, start_step: int | None) -> list[SweepRow]:
    """The sweep rows of one cell, from its report's ``comparisons.csv`` and ``table1.csv``.

    :param report: the cell's report folder.
    :param cell: the cell's name (``r0=0.6,tS=100``).
    :param r0: the cell's r0 (``None``: not swept).
    :param start_step: the cell's tS (``None``: not swept).
    :raises GridResultsError: the report lacks either file.
    """
    report = Path(report)
    tables = {}
    for name in ("comparisons.csv", "table1.csv"):
        path = report / name
        if not path.is_file():
            raise GridResultsError(f"{path}: missing (is {report} a finished cell report?)")
        tables[name] = list(csv.DictReader(io.StringIO(path.read_text())))
    found: dict[tuple[str, str], SweepRow] = {}
    for c in tables["comparisons.csv"]:
        if c["method"] == BASELINE:
            continue
        key = (c["task"], c["method"])
        row = found.setdefault(key, SweepRow(cell, r0, start_step, c["task"], c["method"], 0))
        row.members = max(row.members, int(c["n"]))  # a figure a member lacks has a smaller n
        if c["quantity"] in ("success_project", "success_official"):
            row.values[c["quantity"]] = _number(c["estimate"])
            continue
        for prefix, quantity in _COMPARED:
            if c["quantity"] != quantity:
                continue
            for suffix, column in (("", "estimate"), ("_low", "low"), ("_high", "high"), ("_vs_ppo", "vs_ppo"),
                                   ("_vs_ppo_low", "vs_ppo_low"), ("_vs_ppo_high", "vs_ppo_high"), ("_p", "p")):
                row.values[prefix + suffix] = _number(c[column])
            row.values[prefix + "_verdict"] = c["verdict"] or None
    for t in tables["table1.csv"]:
        row = found.get((t["task"], t["method"]))
        if row is not None:
            row.values["early_ratio"] = _number(t["early_ratio"])
    return list(found.values())


def supported_cell(rows: Sequence[SweepRow], task: str, method: str = "ipd") -> tuple[SweepRow | None, str]:
    """The cell a task's sweep supports as the default of ``method``, and why.

    The rule: among the cells whose evaluation return has a verdict against PPO's that is not
    *below* (by its interval; a cell too small for a verdict does not qualify), whose every
    member reaches the project's success bar and whose state diversity was measured, the one
    with the highest relative state-space diversity (min form). Where nothing qualifies, the
    reason names the filter that left no cell; where the pick's constraint ended no training
    episode, the reason says its members are plain PPO in effect. With a few members per cell, cells are mostly
    indistinguishable from each other, so the pick among candidates is a point estimate: the
    reason says so, and how many candidates there were.

    :param rows: the sweep's rows.
    :param task: the task.
    :param method: the method with peers.
    """
    mine = [r for r in rows if r.task == task and r.method == method]
    if not mine:
        return None, f"no {method} cell of {task} finished"
    # Three filters in turn, so that the reason names the one that left nothing.
    judged = [r for r in mine if r.get("eval_return_verdict") in ("above", "indistinguishable")]
    if not judged:
        if all(r.get("eval_return_verdict") is None for r in mine):
            return None, (f"no {method} cell of {task} has a return verdict against PPO (too few members on a "
                          f"side): the sweep supports no default")
        return None, f"every {method} cell of {task} returns below PPO: the sweep supports no default"
    succeeding = [r for r in judged if r.get("success_project") == 1.0]
    if not succeeding:
        near = max(judged, key=lambda r: (r.get("success_project") or 0.0, r.get("eval_return") or -math.inf))
        return None, (f"no {method} cell of {task} with a return not below PPO's has every member at the success "
                      f"bar: the sweep supports no default (closest: {near.cell}, "
                      f"{_count(near.get('success_project'), near.members)} members at the bar)")
    candidates = [r for r in succeeding if r.get("state_div_vs_ppo") is not None]
    if not candidates:
        return None, (f"the state diversity of {task}'s {method} cells is not measured (no population stores, or "
                      f"too few members): the sweep supports no default")
    best = max(candidates, key=lambda r: r.get("state_div_vs_ppo"))
    why = (f"{len(succeeding)} of {len(mine)} cells {'has' if len(succeeding) == 1 else 'have'} every member at the "
           f"success bar and a return not below PPO's; {best.cell} has the highest relative state diversity of them "
           f"({best.get('state_div_vs_ppo'):.2f} [{best.get('state_div_vs_ppo_low'):.2f}, "
           f"{best.get('state_div_vs_ppo_high'):.2f}]")
    others = [r for r in candidates if r is not best]
    close = [r.cell for r in others if (r.get("state_div_vs_ppo_high") or 0.0) >= (best.get("state_div_vs_ppo_low") or 0.0)]
    if close:
        why += f"; its interval overlaps that of {', '.join(close)}, so the pick over those is a point estimate"
    why += ")"
    if best.get("early_ratio") == 0.0:  # a default whose constraint never acted is plain PPO under another name
        why += "; but its constraint ended none of the training episodes: its members are plain PPO in effect"
        binding = [r for r in candidates if (r.get("early_ratio") or 0.0) > 0.0]
        why += (f"; of the cells whose constraint acted, {max(binding, key=lambda r: r.get('state_div_vs_ppo')).cell} "
                f"ranks first" if binding else "; no cell whose constraint acted passes the rule")
    return best, why


def _count(rate: float | None, members: int) -> str:
    return "—" if rate is None else f"{rate * members:.0f} of {members}"


def sweep_csv(rows: Sequence[SweepRow]) -> bytes:
    """``sweep.csv``: one row per cell, task and method with peers (columns :data:`SWEEP_FIELDS`)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=SWEEP_FIELDS, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: ("" if v is None else v) for k, v in r.row().items()})
    return buf.getvalue().encode()


def _interval(row: SweepRow, prefix: str, digits: int) -> str:
    est, low, high = (row.get(f"{prefix}{s}") for s in ("", "_low", "_high"))
    if est is None:
        return "—"
    return f"{est:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def _against(row: SweepRow, prefix: str, digits: int, signed: bool) -> str:
    est, low, high = (row.get(f"{prefix}_vs_ppo{s}") for s in ("", "_low", "_high"))
    if est is None:
        return "—"
    f = f"{{:+.{digits}f}}" if signed else f"{{:.{digits}f}}"
    verdict = row.get(f"{prefix}_verdict") or "no verdict"
    return f"{f.format(est)} [{f.format(low)}, {f.format(high)}] **{verdict}**"


def sweep_markdown(root: Path, rows: Sequence[SweepRow], missing: Sequence[str]) -> str:
    """``sweep.md``: per task the table of cells and the cell it supports as a default."""
    md = [f"# Sweep report: {root}", "",
          "A row per cell and method with peers. Brackets are bootstrap 95 % intervals over members; against "
          "PPO a return is a difference, a diversity a ratio (relative uniqueness), and the verdict is where that "
          "interval lies. *State diversity* is each member's state-space distance to the nearest other member "
          "of its population (Definition 2's min form), over PPO's. *Early* is the share of training episodes "
          "the constraint ended. Each cell's full report is in its folder.", ""]
    for task in dict.fromkeys(r.task for r in rows):
        md += [f"## {task}", "",
               "| cell | method | eval return | vs PPO | final training return | vs PPO | state diversity / PPO "
               "| action diversity / PPO | success | early |",
               "|---|---|---|---|---|---|---|---|---|---|"]
        for r in (r for r in rows if r.task == task):
            success = r.get("success_project")
            early = r.get("early_ratio")
            md.append(
                f"| {r.cell} | {r.method} | {_interval(r, 'eval_return', 0)} | {_against(r, 'eval_return', 0, True)} "
                f"| {_interval(r, 'final_return', 0)} | {_against(r, 'final_return', 0, True)} "
                f"| {_against(r, 'state_div', 2, False)} | {_against(r, 'action_div', 2, False)} "
                f"| {_count(success, r.members)} "
                f"| {'—' if early is None else f'{early:.3f}'} |")
        for method in dict.fromkeys(r.method for r in rows if r.task == task):
            best, why = supported_cell(rows, task, method)
            md += ["", f"**Default the sweep supports for {method}:** {best.cell if best else 'none'}. {why}."]
        md += ["", f"![return against relative state diversity](sweep_{task}.png)", ""]
    if missing:
        md += ["## Not reported", ""] + [f"* {m}" for m in missing] + [""]
    return "\n".join(md)


def _figure(rows: Sequence[SweepRow], task: str, baseline: Mapping[str, tuple[float, float, float]], path: Path) -> Path:
    from . import figures  # matplotlib only when a report is drawn

    return figures.sweep_cells_figure(
        [(r.cell, r.method, r.get("state_div_vs_ppo"), r.get("state_div_vs_ppo_low"), r.get("state_div_vs_ppo_high"),
          {form: (r.get(form), r.get(f"{form}_low"), r.get(f"{form}_high")) for form in ("eval_return", "final_return")})
         for r in rows if r.task == task],
        baseline, path, task=task)


def _baseline_returns(report: Path, task: str) -> dict[str, tuple[float, float, float]]:
    """PPO's return in both forms with its interval, from a cell report's ``comparisons.csv``."""
    out = {}
    for c in csv.DictReader(io.StringIO((report / "comparisons.csv").read_text())):
        if c["task"] == task and c["method"] == BASELINE:
            form = {"eval_return": "eval_return", "final_training_return": "final_return"}.get(c["quantity"])
            if form:
                out[form] = (float(c["estimate"]), float(c["low"]), float(c["high"]))
    return out


def write_sweep_report(
    run_dir: Path | str,
    out: Path | str,
    *,
    write_cell: Callable[[Path, Path], Any],
    log: Callable[[str], Any] = print,
) -> Path:
    """Report every finished cell of the sweep in ``run_dir`` and write the sweep's own files.

    :param run_dir: the sweep's grid directory (its ``grid.json`` lists the sweep).
    :param out: the report folder; cell ``c``'s report goes to ``out/c``.
    :param write_cell: writes one cell's report: ``write_cell(cell_dir, cell_out)`` (the caller's
        :func:`~agents.reporting.report.write_report` with its render settings).
    :param log: where progress lines go.
    :returns: the path of ``sweep.md``.
    :raises GridResultsError: ``run_dir`` is not a sweep, or no cell has finished.
    """
    root, out = Path(run_dir), Path(out)
    spec = _grid_spec(root)
    if not is_sweep(root):
        raise GridResultsError(f"{root}: its {GRID_FILE} lists no sweep (one threshold and start step at most)")
    rows: list[SweepRow] = []
    missing: list[str] = []
    baselines: dict[str, dict[str, tuple[float, float, float]]] = {}
    for name, r0, ts in sweep_cells(spec.get("thresholds") or (), spec.get("start_steps") or ()):
        cell_dir = root / name
        try:
            log(f"[sweep] cell {name}")
            write_cell(cell_dir, out / name)
        except GridResultsError as exc:
            missing.append(f"{name}: {exc}")
            continue
        cell_rows = read_cell(out / name, name, r0, ts)
        reported = {(r.task, r.method) for r in cell_rows}
        expected = [(t, m) for t in spec.get("tasks") or () for m in spec.get("methods") or () if m != BASELINE]
        absent = [f"{t} {m}" for t, m in expected if (t, m) not in reported]
        if absent:
            missing.append(f"{name}: {', '.join(absent)} not finished")
        rows += cell_rows
        for task in {r.task for r in cell_rows} - set(baselines):
            baselines[task] = _baseline_returns(out / name, task)
    if not rows:
        raise GridResultsError(f"{root}: no sweep cell has a finished population with peers ({'; '.join(missing)})")
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "sweep.csv", sweep_csv(rows))
    for task in dict.fromkeys(r.task for r in rows):
        _figure(rows, task, baselines.get(task, {}), out / f"sweep_{task}.png")
    path = out / "sweep.md"
    atomic_write_bytes(path, sweep_markdown(root, rows, missing).encode())
    log(f"[sweep] {len(rows)} rows from {len({r.cell for r in rows})} cells: {path}")
    return path
