"""Table 1 of a grid report: each population's figures against its task's plain-PPO baseline,
the settings they were trained with, and what the numbers show, as Markdown and CSV.

The measures themselves are :mod:`agents.evaluation.measures`; this module picks them per
population (:class:`TableRow`) and words them, never assuming a conclusion.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..runs.grid_results import BASELINE, GridResults, PopulationRuns, finite
from ..methods import METHODS
from ..evaluation.measures import final_value, relative_uniqueness, success_rate, training_early_ratio, training_early_ratio_would_be
from ..methods.roles import enforces, measures_only, method_names, novelty_term, uses_novelty_signal

__all__ = [
    "WINDOW",
    "CSV_FIELDS",
    "TableRow",
    "table_rows",
    "selection_rule",
    "novelty_offset",
    "novelty_signal",
    "settings_lines",
    "method_state_lines",
    "table_notes",
    "table_markdown",
    "table_csv",
]

#: Rolling-mean window (iterations) of the training return, for success and the learning curves.
WINDOW = 5

_SELECTION_RULES = {
    "best": "the iteration with the best training score mean_return × (1 − early_ratio)",
    "eval": "the iteration whose mean action returns most on deterministic selection episodes",
    "last": "the policy at the end of training",
}


def selection_rule(pop: PopulationRuns) -> str | None:
    """The population's checkpoint rule in a few words, with its scoring window when it has one.

    :param pop: the population (its ``run_config.json``).
    """
    select = pop.setting("select")
    if select == "eval":
        every, share, episodes = (pop.setting(k) for k in ("select_every", "select_from", "select_episodes"))
        return f"eval ({episodes} episodes every {every} iterations from {share:.0%} of training)"
    if select != "best":
        return select
    steps, episodes = pop.setting("select_min_steps"), pop.setting("select_min_episodes")
    if steps is None and episodes is None:  # runs from before the window scored one iteration's episodes
        return "best (one iteration's episodes)"
    return f"best (window ≥ {int(steps or 0):,} steps, ≥ {int(episodes or 1)} episodes)"


def novelty_signal(pop: PopulationRuns) -> str:
    """What the method's ``U`` is made of: ``running`` (a run without the setting) or ``step``.

    :param pop: the population (its ``run_config.json``).
    """
    return str(pop.setting("novelty_signal") or "running")


def novelty_offset(pop: PopulationRuns) -> str:
    """The offset of WSR's and TNB's novelty term ``U − offset``: a number, or ``r0`` (the paper's form).

    :param pop: the population (its ``run_config.json``; a run without the setting used r0).
    """
    offset = pop.setting("novelty_offset")
    return "r0" if offset in (None, "r0") else f"{float(offset):g}"
_DASH = "—"


# ---------------------------------------------------------------------------------------- table
@dataclass
class TableRow:
    """One cell row of Table 1: a population's figures against its task's PPO baseline."""

    task: str
    method: str
    members: int
    steps_per_member: int | None
    threshold: float | None
    select: str | None
    return_mean: float | None  #: over members of their deterministic evaluation return
    return_std: float | None
    success_rate: float | None  #: ``None``: no PPO baseline (or no training episode to judge by)
    success_bar: float | None  #: PPO's mean final training return
    relative_uniqueness: float | None  #: ``None``: no PPO baseline, or fewer than 2 members
    uniqueness_mean: float | None  #: the population's mean pairwise uniqueness
    early_ratio: float | None  #: mean over members of their training early-termination ratio
    member_returns: list[float | None] = field(default_factory=list)  #: one per member, None: not evaluated
    #: each member's mean uniqueness to the others, over PPO's mean pairwise uniqueness
    member_relative_uniqueness: list[float | None] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: the constraint's metric the population trained with (``None``: plain PPO, which compares nothing)
    metric: str | None = None


def _mean_std(values: Sequence[float | None]) -> tuple[float | None, float | None]:
    values = [v for v in values if finite(v)]
    if not values:
        return None, None
    return float(np.mean(values)), float(np.std(values))


def _early_ratio(rows: Sequence[dict]) -> float:
    """The member's training early ratio: the would-be ratio where ``metrics.csv`` logs one (WSR and TNB
    end no episode, so their own ratio is 0 however often the constraint is violated)."""
    would_be = training_early_ratio_would_be(rows)
    return would_be if would_be is not None else training_early_ratio(rows)


def _population_row(pop: PopulationRuns, baseline: PopulationRuns | None) -> TableRow:
    members = pop.members
    # One entry per member (None: not evaluated), aligned with member_relative_uniqueness.
    returns = [float(m["eval_return_mean"]) if finite(m.get("eval_return_mean")) else None for m in members]
    mean, std = _mean_std(returns)
    early = [_early_ratio(pop.member_rows(m["index"])) for m in members]
    early = [e for e in early if finite(e)]
    uniqueness = pop.summary.get("population", {}).get("uniqueness_mean")
    row = TableRow(
        task=pop.task,
        method=pop.method,
        members=len(members),
        steps_per_member=pop.steps_per_member,
        threshold=pop.summary.get("threshold"),
        select=selection_rule(pop),
        metric=None if pop.method == BASELINE else pop.setting("metric", "l2"),
        return_mean=mean,
        return_std=std,
        success_rate=None,
        success_bar=None,
        relative_uniqueness=None,
        uniqueness_mean=uniqueness if finite(uniqueness) else None,
        early_ratio=float(np.mean(early)) if early else None,
        member_returns=returns,
    )
    if baseline is None:
        row.notes.append(f"no {BASELINE} population for {pop.task}: no success rate or relative uniqueness")
        row.member_relative_uniqueness = [None] * len(members)
        return row
    try:
        rate, _, bar = success_rate(
            [pop.member_rows(m["index"]) for m in members],
            [baseline.member_rows(m["index"]) for m in baseline.members],
            WINDOW,
        )
        row.success_rate, row.success_bar = rate, bar
    except ValueError as exc:  # a PPO member that finished no training episode has no final return
        row.notes.append(f"success rate of {pop.label}: {exc}")
    ppo_u = baseline.summary.get("population", {}).get("uniqueness_mean")
    if not (finite(ppo_u) and ppo_u > 0):
        row.notes.append(f"{baseline.label} has no pairwise uniqueness (fewer than 2 members?): no relative uniqueness")
        row.member_relative_uniqueness = [None] * len(members)
        return row
    if row.uniqueness_mean is not None:
        row.relative_uniqueness = relative_uniqueness(row.uniqueness_mean, ppo_u)
    row.member_relative_uniqueness = [
        relative_uniqueness(m["uniqueness_mean"], ppo_u) if finite(m.get("uniqueness_mean")) else None
        for m in members
    ]
    return row


def table_rows(grid: GridResults) -> list[TableRow]:
    """Table 1, a row per population, task by task (methods in :data:`agents.METHODS` order).

    :param grid: from :func:`~agents.runs.grid_results.load_grid`.
    """
    return [_population_row(pop, grid.baseline(pop.task)) for pop in grid.all()]


# ---------------------------------------------------------------------------------------- numbers as text
def _fmt(x: float | None, spec: str = ".3g") -> str:
    return _DASH if x is None or not finite(x) else format(x, spec)


def _return_cell(row: TableRow) -> str:
    if row.return_mean is None:
        return _DASH
    return f"{row.return_mean:.1f} ± {row.return_std:.1f}"


def method_state_lines(pop: PopulationRuns) -> list[str]:
    """A line per column of the method's own ``metrics.csv`` columns (Lagrangian IPD: its multiplier):
    each member's value at its last iteration and their mean.

    :param pop: the population.
    """
    entry = METHODS.get(pop.method)
    lines = []
    for column in entry.metrics if entry is not None else ():
        values = [(m["index"], final_value(pop.member_rows(m["index"]), column)) for m in pop.members]
        known = [v for _, v in values if v is not None]
        if not known:  # a column this population never logged (the return guard's floor, off)
            continue
        cells = ", ".join(f"m{i} {_fmt(v)}" for i, v in values)
        mean = f" (mean {np.mean(known):.3g})" if known else ""
        lines.append(f"  - {pop.method.upper()}: `{column}` at the end of training: {cells}{mean}")
    return lines


def settings_lines(grid: GridResults, rows: Sequence[TableRow]) -> list[str]:
    """The header: budgets, thresholds and the checkpoint selection rule, from the runs' settings."""
    lines = []
    for task in grid.tasks:
        mine = [r for r in rows if r.task == task]
        budgets = sorted({r.steps_per_member for r in mine if r.steps_per_member is not None})
        budget = ", ".join(f"{b:,}" for b in budgets) or _DASH
        constrained = [r for r in mine if r.method != BASELINE and r.threshold is not None]
        thresholds = sorted({float(r.threshold) for r in constrained})
        r0 = ", ".join(f"{t:g}" for t in thresholds) or _DASH
        if len(thresholds) > 1:
            r0 += " (" + ", ".join(f"{r.method.upper()} {r.threshold:g}" for r in constrained) + ")"
        planned = (grid.spec or {}).get("budgets", {})
        if isinstance(planned, dict) and finite(planned.get(task)) and [int(planned[task])] != budgets:
            budget += f" environment steps per member (grid.json budget {int(planned[task]):,}, in whole PPO iterations)"
        else:
            budget += " environment steps per member"
        bars = {r.success_bar for r in mine if r.success_bar is not None}
        bar = f"; success bar (PPO's mean final training return) {bars.pop():.1f}" if len(bars) == 1 else ""
        shaped = [p for m, p in grid.populations[task].items() if novelty_term(m)]
        offsets = "; novelty term U − offset with offset " + ", ".join(
            f"{p.method.upper()} {novelty_offset(p)}" for p in shaped) if shaped else ""
        enforcing = [m for m in grid.populations[task] if enforces(m)]
        measuring = [m for m in grid.populations[task] if measures_only(m)]
        whose = f"{method_names(enforcing)}'s constraint" if enforcing else "the constraint"
        measured = f"; measured only by {method_names(measuring)}" if measuring else ""
        per_step = [m for m, p in grid.populations[task].items() if uses_novelty_signal(m) and novelty_signal(p) == "step"]
        signal = (f"; U is each step's nearest-peer distance for {method_names(per_step)} (--novelty-signal step)"
                  if per_step else "")
        lines.append(f"- **{task}**: {budget}; threshold r0 = {r0} ({whose}{measured}){offsets}{signal}{bar}")
        lines += [line for pop in grid.populations[task].values() for line in method_state_lines(pop)]
    rules = sorted({r.select for r in rows if r.select})
    explained = "; ".join(f"{k.split(' ')[0]}: {_SELECTION_RULES.get(k.split(' ')[0], k)}" for k in
                          dict.fromkeys(sorted(rules, key=lambda k: k.split(' ')[0])))
    if len(rules) == 1:
        lines.append(f"- Checkpoint kept per member: **{rules[0]}**, {explained.split(': ', 1)[-1]}.")
    elif rules:
        lines.append(f"- Checkpoint kept per member: **the methods differ**, see the *Selection* column ({explained}).")
    lines.append(f"- Return: deterministic evaluation return of each member, mean ± std over the members (the "
                 f"population std, ddof 0: the members' spread, not an interval; intervals are below). "
                 f"Success: a member's {WINDOW}-iteration rolling training return reaches the PPO population's "
                 f"mean final training return. Relative uniqueness: the population's mean pairwise uniqueness "
                 f"over PPO's. Early ratio: fraction of training episodes ended by the constraint (methods that only "
                 f"measure it: that it would have ended, where metrics.csv logs it), mean over members.")
    if grid.spec:
        shown = {k: v for k, v in grid.spec.items() if isinstance(v, (str, int, float, bool)) or (
            isinstance(v, list) and len(v) <= 6 and all(isinstance(x, (str, int, float)) for x in v))}
        if shown:
            text = {k: ", ".join(map(str, v)) if isinstance(v, list) else str(v) for k, v in shown.items()}
            lines.append("- GridResults (grid.json): " + "; ".join(f"{k} {v}" for k, v in text.items()) + ".")
    return lines


def _fallbacks(grid: GridResults) -> list[str]:
    """A note for each population where ``best`` kept the last policy (no scoring window filled)."""
    notes = []
    for pop in grid.all():
        if pop.setting("select") != "best":
            continue
        last = [f"m{m['index']}" for m in pop.members if m.get("selected") == "last"]
        if last:
            notes.append(f"{pop.label}: {', '.join(last)} kept the last policy (no scoring window was filled)")
    return notes


def table_notes(grid: GridResults, rows: Sequence[TableRow]) -> list[str]:
    """The notes under the table: cells left empty and why, unfinished or incomplete populations,
    members whose checkpoint rule fell back to the last policy.

    :param grid: the grid.
    :param rows: its Table 1.
    """
    notes = [n for r in rows for n in r.notes] + grid.skipped + _missing_members(grid, rows) + _fallbacks(grid)
    return list(dict.fromkeys(notes))


def _missing_members(grid: GridResults, rows: Sequence[TableRow]) -> list[str]:
    """A note for each population with fewer members than ``grid.json`` asks for (a run in progress)."""
    wanted = (grid.spec or {}).get("members")
    if not finite(wanted):
        return []
    return [f"{r.task}/{r.method} has {r.members} of the grid's {int(wanted)} members" for r in rows
            if r.members < wanted]


def table_markdown(rows: Sequence[TableRow]) -> list[str]:
    vary_steps = len({(r.task, r.steps_per_member) for r in rows}) > len({r.task for r in rows})
    vary_select = len({r.select for r in rows}) > 1
    # a column of metrics once any population trained with one other than the default (w2, l1, ...)
    show_metric = bool({r.metric for r in rows} - {None, "l2"})
    head = ["Task", "Method", "Members"] + (["Steps/member"] if vary_steps else []) + (
        ["Selection"] if vary_select else []) + (["Metric"] if show_metric else []) + [
        "Return (mean ± std, ddof 0)", "Success rate", "Relative uniqueness", "Early ratio (training)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        cells = [r.task, r.method.upper(), str(r.members)]
        if vary_steps:
            cells.append(f"{r.steps_per_member:,}" if r.steps_per_member else _DASH)
        if vary_select:
            cells.append(r.select or _DASH)
        if show_metric:
            cells.append(r.metric or _DASH)
        cells += [_return_cell(r), _fmt(r.success_rate, ".2f"), _fmt(r.relative_uniqueness, ".2f"),
                  _fmt(r.early_ratio, ".3f")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


#: Columns of ``table1.csv``, one per :class:`TableRow` figure.
CSV_FIELDS = ("task", "method", "members", "steps_per_member", "threshold", "select", "return_mean", "return_std",
              "success_rate", "success_bar", "relative_uniqueness", "uniqueness_mean", "early_ratio", "metric")


def table_csv(rows: Sequence[TableRow]) -> bytes:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_FIELDS)
    for r in rows:
        writer.writerow(["" if getattr(r, f) is None else repr(getattr(r, f)) if isinstance(getattr(r, f), float)
                         else getattr(r, f) for f in CSV_FIELDS])
    return out.getvalue().encode()

