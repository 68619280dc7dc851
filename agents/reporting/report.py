"""The report of a grid of population runs: the paper's Table 1, its figures and what they show.

    ipd-report runs/repro --out runs/repro/report

reads ``RUN_DIR/<task>/<method>/`` (see :mod:`agents.reporting.grid_runs`) and writes
``report.md``, ``table1.csv`` and PNG figures to the report folder:

* **Table 1**: per task and method, the members' deterministic evaluation return (mean ± std
  over members), the success rate and relative uniqueness against the task's plain-PPO
  population, and the training early-termination ratio (:mod:`agents.reporting.measures`);
* **Fig. 3** relative uniqueness against return, **Fig. 5** box plots of the returns, the
  learning curves, a ``D^rho`` heatmap per task on the pooled evaluation states, and motion
  strips (paper Fig. 2) rendered off-screen (:mod:`agents.reporting.rendering`);
* a paragraph per task, from the numbers, saying whether IPD meets the paper's bar.

Bad input is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn, Sequence

import numpy as np

from ipd_zoo.core.distances import uniqueness_matrix
from ipd_zoo.store.atomic import atomic_write_bytes

from ..methods import METHODS
from . import figures
from .evaluation import evaluate_policy, evaluation_seed
from .grid_runs import BASELINE, Grid, GridError, PopulationRuns, finite, load_grid
from .measures import relative_uniqueness, rolling_mean, success_rate, training_early_ratio

__all__ = [
    "TableRow",
    "RenderSettings",
    "table_rows",
    "what_it_shows",
    "selection_rule",
    "novelty_offset",
    "pooled_uniqueness",
    "write_report",
    "build_parser",
    "main",
    "WINDOW",
]

#: Rolling-mean window (iterations) of the training return, for success and the learning curves.
WINDOW = 5
#: At most this many pooled states for a task's heatmap, an equal share from every member.
MAX_POOLED_STATES = 6000
_SELECTION_RULES = {
    "best": "the iteration with the best training score mean_return × (1 − early_ratio)",
    "last": "the policy at the end of training",
}


def selection_rule(pop: PopulationRuns) -> str | None:
    """The population's checkpoint rule in a few words, with its scoring window when it has one.

    :param pop: the population (its ``run_config.json``).
    """
    select = pop.setting("select")
    if select != "best":
        return select
    steps, episodes = pop.setting("select_min_steps"), pop.setting("select_min_episodes")
    if steps is None and episodes is None:  # runs from before the window scored one iteration's episodes
        return "best (one iteration's episodes)"
    return f"best (window ≥ {int(steps or 0):,} steps, ≥ {int(episodes or 1)} episodes)"


def novelty_offset(pop: PopulationRuns) -> str:
    """The offset of WSR's and TNB's novelty term ``U − offset``: a number, or ``r0`` (the paper's form).

    :param pop: the population (its ``run_config.json``; a run without the setting used r0).
    """
    offset = pop.setting("novelty_offset")
    return "r0" if offset is None else f"{float(offset):g}"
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


def _mean_std(values: Sequence[float | None]) -> tuple[float | None, float | None]:
    values = [v for v in values if finite(v)]
    if not values:
        return None, None
    return float(np.mean(values)), float(np.std(values))


def _population_row(pop: PopulationRuns, baseline: PopulationRuns | None) -> TableRow:
    members = pop.members
    # One entry per member (None: not evaluated), aligned with member_relative_uniqueness.
    returns = [float(m["eval_return_mean"]) if finite(m.get("eval_return_mean")) else None for m in members]
    mean, std = _mean_std(returns)
    early = [training_early_ratio(pop.member_rows(m["index"])) for m in members]
    early = [e for e in early if finite(e)]
    uniqueness = pop.summary.get("population", {}).get("uniqueness_mean")
    row = TableRow(
        task=pop.task,
        method=pop.method,
        members=len(members),
        steps_per_member=pop.steps_per_member,
        threshold=pop.summary.get("threshold"),
        select=selection_rule(pop),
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


def table_rows(grid: Grid) -> list[TableRow]:
    """Table 1, a row per population, task by task (methods in :data:`agents.METHODS` order).

    :param grid: from :func:`~agents.reporting.grid_runs.load_grid`.
    """
    return [_population_row(pop, grid.baseline(pop.task)) for pop in grid.all()]


# ---------------------------------------------------------------------------------------- uniqueness
def pooled_uniqueness(
    policies: Sequence[Any], states: Sequence[np.ndarray], *, metric: str = "l2", max_states: int = MAX_POOLED_STATES,
    chunk: int = 1000,
) -> np.ndarray:
    """``D^rho`` between every pair of policies on one pooled state set (symmetric).

    The pool is the union of every member's visited states, thinned evenly to an equal share
    of at most ``max_states`` per member so each member's visits weigh the same.

    :param policies: the ``N`` policies, batch callables ``(B, obs_dim) -> (B, act_dim)``.
    :param states: each member's visited states ``(S_i, obs_dim)``.
    :param metric: the action distance (the runs' constraint metric).
    :param max_states: cap on the pooled states.
    :param chunk: states per call, to bound memory (``N x N x chunk`` distances at once).
    """
    if len(policies) != len(states):
        raise ValueError(f"{len(states)} state sets for {len(policies)} policies")
    share = max(1, max_states // max(1, len(states)))
    pool = []
    for batch in states:
        batch = np.asarray(batch, dtype=np.float64)
        if len(batch) > share:
            batch = batch[np.linspace(0, len(batch) - 1, share).astype(np.int64)]
        pool.append(batch)
    pooled = np.concatenate(pool)
    total = np.zeros((len(policies), len(policies)))
    for start in range(0, len(pooled), chunk):  # the mean over states, one chunk at a time
        part = pooled[start : start + chunk]
        total += uniqueness_matrix(list(policies), part, metric) * len(part)
    return total / len(pooled)


def _task_metric(pops: Sequence[PopulationRuns]) -> str:
    metrics = {pop.setting("metric", "l2") for pop in pops} - {None}
    return metrics.pop() if len(metrics) == 1 else "l2"


# ---------------------------------------------------------------------------------------- numbers as text
def _fmt(x: float | None, spec: str = ".3g") -> str:
    return _DASH if x is None or not finite(x) else format(x, spec)


def _return_cell(row: TableRow) -> str:
    if row.return_mean is None:
        return _DASH
    return f"{row.return_mean:.1f} ± {row.return_std:.1f}"


def what_it_shows(rows: Sequence[TableRow]) -> list[str]:
    """What each task's numbers show, one paragraph per task (computed from the rows, never assumed).

    :param rows: Table 1 (:func:`table_rows`).
    """
    paragraphs = []
    for task in dict.fromkeys(r.task for r in rows):
        mine = {r.method: r for r in rows if r.task == task}
        parts = []
        with_return = [r for r in mine.values() if r.return_mean is not None]
        if with_return:
            best = max(with_return, key=lambda r: r.return_mean)
            parts.append(f"the highest mean return is {best.method.upper()}'s ({best.return_mean:.1f})")
        with_u = [r for r in mine.values() if r.relative_uniqueness is not None and r.method != BASELINE]
        if with_u:
            best = max(with_u, key=lambda r: r.relative_uniqueness)
            parts.append(f"the highest relative uniqueness is {best.method.upper()}'s ({best.relative_uniqueness:.2f})")
        text = f"**{task}**: " + ("; ".join(parts) if parts else "no figures") + ". "
        ipd, ppo = mine.get("ipd"), mine.get(BASELINE)
        if ipd is None:
            text += "There is no IPD population here, so the paper's bar is not assessed."
        elif ppo is None:
            text += f"There is no {BASELINE.upper()} baseline here, so the paper's bar cannot be assessed."
        else:
            text += _ipd_bar(ipd, ppo, [mine[m] for m in ("wsr", "tnb") if m in mine])
        paragraphs.append(text)
    return paragraphs


def _ipd_bar(ipd: TableRow, ppo: TableRow, rivals: Sequence[TableRow]) -> str:
    """The paper's claims for IPD on one task, each met or not met from the numbers."""
    checks: list[tuple[str, bool | None]] = []
    if ipd.return_mean is not None and ppo.return_mean is not None:
        checks.append((f"mean return at least PPO's ({ipd.return_mean:.1f} vs {ppo.return_mean:.1f})",
                       ipd.return_mean >= ppo.return_mean))
    else:
        checks.append(("mean return at least PPO's (no returns)", None))
    u = ipd.relative_uniqueness
    checks.append((f"relative uniqueness above 1 ({_fmt(u, '.2f')})", None if u is None else u > 1.0))
    s = ipd.success_rate
    checks.append((f"success rate 1.0 ({_fmt(s, '.2f')})", None if s is None else s >= 1.0))
    if rivals:
        short = []
        for r in rivals:
            if not (ipd.return_mean is not None and r.return_mean is not None and ipd.return_mean > r.return_mean):
                short.append(f"{r.method.upper()}'s return {_fmt(r.return_mean, '.1f')}")
            if not (u is not None and r.relative_uniqueness is not None and u > r.relative_uniqueness):
                short.append(f"{r.method.upper()}'s relative uniqueness {_fmt(r.relative_uniqueness, '.2f')}")
        names = " and ".join(r.method.upper() for r in rivals)
        detail = f" (not above {', '.join(short)})" if short else ""
        checks.append((f"better than {names} on both return and relative uniqueness{detail}", not short))
    else:
        checks.append(("better than WSR and TNB (neither was run)", None))
    words = {True: "met", False: "not met", None: "not assessed"}
    listed = "; ".join(f"{name}: {words[ok]}" for name, ok in checks)
    assessed = [ok for _, ok in checks if ok is not None]
    overall = "met" if assessed and all(assessed) and len(assessed) == len(checks) else (
        "not met" if any(ok is False for _, ok in checks) else "not fully assessed")
    return f"IPD against the paper's bar — {listed}. Overall: **{overall}**."


def _settings_lines(grid: Grid, rows: Sequence[TableRow]) -> list[str]:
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
        shaped = [p for m, p in grid.populations[task].items() if m in ("wsr", "tnb")]
        offsets = "; novelty term U − offset with offset " + ", ".join(
            f"{p.method.upper()} {novelty_offset(p)}" for p in shaped) if shaped else ""
        lines.append(f"- **{task}**: {budget}; threshold r0 = {r0} (IPD's constraint; measured only by WSR and "
                     f"TNB){offsets}{bar}")
    rules = sorted({r.select for r in rows if r.select})
    explained = "; ".join(f"{k.split(' ')[0]}: {_SELECTION_RULES.get(k.split(' ')[0], k)}" for k in
                          dict.fromkeys(sorted(rules, key=lambda k: k.split(' ')[0])))
    if len(rules) == 1:
        lines.append(f"- Checkpoint kept per member: **{rules[0]}**, {explained.split(': ', 1)[-1]}.")
    elif rules:
        lines.append(f"- Checkpoint kept per member: **the methods differ**, see the *Selection* column ({explained}).")
    lines.append(f"- Return: deterministic evaluation return of each member, mean ± std over the members. "
                 f"Success: a member's {WINDOW}-iteration rolling training return reaches the PPO population's "
                 f"mean final training return. Relative uniqueness: the population's mean pairwise uniqueness "
                 f"over PPO's. Early ratio: fraction of training episodes ended by the constraint, mean over members.")
    if grid.spec:
        shown = {k: v for k, v in grid.spec.items() if isinstance(v, (str, int, float, bool)) or (
            isinstance(v, list) and len(v) <= 6 and all(isinstance(x, (str, int, float)) for x in v))}
        if shown:
            text = {k: ", ".join(map(str, v)) if isinstance(v, list) else str(v) for k, v in shown.items()}
            lines.append("- Grid (grid.json): " + "; ".join(f"{k} {v}" for k, v in text.items()) + ".")
    return lines


def _fallbacks(grid: Grid) -> list[str]:
    """A note for each population where ``best`` kept the last policy (no scoring window filled)."""
    notes = []
    for pop in grid.all():
        if pop.setting("select") != "best":
            continue
        last = [f"m{m['index']}" for m in pop.members if m.get("selected") == "last"]
        if last:
            notes.append(f"{pop.label}: {', '.join(last)} kept the last policy (no scoring window was filled)")
    return notes


def _missing_members(grid: Grid, rows: Sequence[TableRow]) -> list[str]:
    """A note for each population with fewer members than ``grid.json`` asks for (a run in progress)."""
    wanted = (grid.spec or {}).get("members")
    if not finite(wanted):
        return []
    return [f"{r.task}/{r.method} has {r.members} of the grid's {int(wanted)} members" for r in rows
            if r.members < wanted]


def _table_markdown(rows: Sequence[TableRow]) -> list[str]:
    vary_steps = len({(r.task, r.steps_per_member) for r in rows}) > len({r.task for r in rows})
    vary_select = len({r.select for r in rows}) > 1
    head = ["Task", "Method", "Members"] + (["Steps/member"] if vary_steps else []) + (
        ["Selection"] if vary_select else []) + [
        "Return (mean ± std)", "Success rate", "Relative uniqueness", "Early ratio (training)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        cells = [r.task, r.method.upper(), str(r.members)]
        if vary_steps:
            cells.append(f"{r.steps_per_member:,}" if r.steps_per_member else _DASH)
        if vary_select:
            cells.append(r.select or _DASH)
        cells += [_return_cell(r), _fmt(r.success_rate, ".2f"), _fmt(r.relative_uniqueness, ".2f"),
                  _fmt(r.early_ratio, ".3f")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


#: Columns of ``table1.csv``, one per :class:`TableRow` figure.
CSV_FIELDS = ("task", "method", "members", "steps_per_member", "threshold", "select", "return_mean", "return_std",
              "success_rate", "success_bar", "relative_uniqueness", "uniqueness_mean", "early_ratio")


def _table_csv(rows: Sequence[TableRow]) -> bytes:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_FIELDS)
    for r in rows:
        writer.writerow(["" if getattr(r, f) is None else repr(getattr(r, f)) if isinstance(getattr(r, f), float)
                         else getattr(r, f) for f in CSV_FIELDS])
    return out.getvalue().encode()


# ---------------------------------------------------------------------------------------- figures
def _fig3(grid: Grid, rows: Sequence[TableRow], out: Path) -> Path:
    points = {t: {} for t in grid.tasks}
    for r in rows:
        points[r.task][r.method] = (r.member_relative_uniqueness, r.member_returns)
    notes = {t: f"no {BASELINE} population: relative uniqueness is undefined" for t in grid.tasks
             if grid.baseline(t) is None}
    return figures.uniqueness_vs_return(points, out / "fig3_uniqueness_vs_return.png", notes=notes)


def _fig5(grid: Grid, rows: Sequence[TableRow], out: Path) -> Path:
    returns = {t: {} for t in grid.tasks}
    for r in rows:
        returns[r.task][r.method] = r.member_returns
    return figures.return_boxes(returns, out / "fig5_return_boxes.png")


def _curves(grid: Grid, task: str, out: Path) -> Path:
    panels = {}
    for method, pop in grid.populations[task].items():
        curves = []
        for m in pop.members:
            rows = pop.member_rows(m["index"])
            curves.append(figures.MemberCurve(
                label=f"m{m['index']}",
                steps=np.array([float(r["global_step"]) for r in rows]),
                returns=rolling_mean([r["episode_return_mean"] for r in rows], WINDOW),
                early_ratio=rolling_mean([r["early_ratio"] for r in rows], WINDOW),
            ))
        panels[f"{task} / {method.upper()}"] = curves
    return figures.learning_curves(panels, out / f"learning_curves_{task}.png",
                                   title=f"{task}: training return per member (solid) and the members' "
                                   "early-termination ratio (dotted)", window=WINDOW)


def _heatmap(grid: Grid, task: str, out: Path) -> Path:
    pops = list(grid.populations[task].values())
    policies, states, labels, groups = [], [], [], []
    for pop in pops:
        for member in pop.store_members():
            policies.append(member.policy)
            if (pop.path / "eval" / f"{member.name}.npz").is_file():
                states.append(pop.states(member.name))
            else:  # a store brought in without its evaluation: evaluate it again, as the summary does
                seed = evaluation_seed(member.metadata.get("seed", member.index))
                episodes = int(pop.setting("eval_episodes", 10))
                states.append(evaluate_policy(member.policy, task, episodes, seed=seed).states)
            labels.append(f"{pop.method} m{member.index}")
        groups.append((pop.method, len(pop.members)))
    metric = _task_metric(pops)
    matrix = pooled_uniqueness(policies, states, metric=metric)
    return figures.uniqueness_heatmap(matrix, labels, groups, out / f"uniqueness_{task}.png",
                                      title=f"{task}: D^ρ between members on the pooled evaluation states",
                                      metric=metric)


# ---------------------------------------------------------------------------------------- motion strips
@dataclass
class RenderSettings:
    """How the motion strips (and videos) are rendered."""

    snapshots: int = 8
    width: int = 240
    height: int = 180
    max_steps: int | None = None
    videos: bool = False
    video_format: str = "mp4"
    #: keep every n-th frame for a strip without video (a strip shows a few; software GL is slow)
    strip_every: int = 10


#: Constraint settings recorded in a member's metadata that the rendered episode reuses.
_SPEC_KEYS = ("rule", "start_step", "bound", "vote_rule", "metric")


def _strip(pop: PopulationRuns, out: Path, settings: RenderSettings, log) -> tuple[Path, list[Path]]:
    """One episode per member (its first evaluation episode), a motion strip of them, videos if asked."""
    from .rendering import motion_strip, record_episode, write_video

    members = pop.store_members()
    has_peers = METHODS[pop.method].has_peers
    episodes, videos = [], []
    for member in members:
        # Against the earlier members, as in training: the strip marks where the constraint would fire.
        peers = [m.policy for m in members if m.index < member.index] if has_peers else []
        spec = member.metadata.get("constraint_spec") or {}
        episode = record_episode(
            member.policy, pop.task, seed=evaluation_seed(member.metadata.get("seed", member.index)),
            max_steps=settings.max_steps, width=settings.width, height=settings.height,
            every=1 if settings.videos else settings.strip_every, peers=peers,
            threshold=pop.summary.get("threshold") if peers else None,
            constraint={k: spec[k] for k in _SPEC_KEYS if k in spec} if peers else None,
        )
        episodes.append(episode)
        if settings.videos:
            videos.append(write_video(episode.frames, out / "videos" / pop.task / pop.method /
                                      f"{member.name}.{settings.video_format}", fps=episode.fps))
        log(f"rendered {pop.label} {member.name}: return {episode.episode_return:.0f}, {episode.length} steps")
    strip = motion_strip(episodes, out / f"motion_{pop.task}_{pop.method}.png",
                         labels=[f"m{m.index}" for m in members], snapshots=settings.snapshots, max_width=2000,
                         title=f"{pop.task}, {pop.method.upper()}: one episode per member")
    atomic_write_bytes(strip, figures.compact_png(strip.read_bytes()))  # rendered frames: palette keeps it small
    return strip, videos


# ---------------------------------------------------------------------------------------- the report
def _figure(lines: list[str], out: Path, path: Path, caption: str) -> None:
    """Embed the figure with its caption (the alt text is the file's name)."""
    lines += [f"![{path.stem}]({path.relative_to(out).as_posix()})", "", f"*{caption}*", ""]


def write_report(
    run_dir: Path | str,
    out: Path | str,
    *,
    render: RenderSettings | None = None,
    log=print,
) -> Path:
    """Write ``report.md``, ``table1.csv`` and the figures of the grid in ``run_dir`` to ``out``.

    :param run_dir: the grid directory ``RUN_DIR/<task>/<method>/``.
    :param out: the report folder (created).
    :param render: motion-strip settings; ``None`` skips the motion strips (``--no-render``).
    :param log: where progress lines go.
    :returns: the path of ``report.md``.
    :raises GridError: the run directory cannot be reported on.
    :raises agents.reporting.rendering.RenderError: rendering was asked for and cannot work here.
    """
    grid = load_grid(run_dir)
    out = Path(out)
    if render is not None:
        from .rendering import check_gl

        check_gl()  # before anything is written: a missing GL library fails the report at once
    rows = table_rows(grid)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "table1.csv", _table_csv(rows))

    md = [f"# Population report: {grid.path}", "", "## Table 1", ""]
    md += _settings_lines(grid, rows) + [""] + _table_markdown(rows) + [""]
    notes = [n for r in rows for n in r.notes] + grid.skipped + _missing_members(grid, rows) + _fallbacks(grid)
    if notes:
        md += ["Notes:", ""] + [f"- {n}" for n in dict.fromkeys(notes)] + [""]
    md += ["The same table, in full precision: [table1.csv](table1.csv).", "", "## What this shows", ""]
    md += [p + "\n" for p in what_it_shows(rows)]

    md += ["## Figures", ""]
    _figure(md, out, _fig3(grid, rows, out),
            "Fig. 3: each member's relative uniqueness against its evaluation return; look for points up and to "
            "the right of the dashed PPO line.")
    _figure(md, out, _fig5(grid, rows, out),
            "Fig. 5: the spread of the members' evaluation returns per method; compare each box with PPO's.")
    for task in grid.tasks:
        _figure(md, out, _curves(grid, task, out),
                f"Learning curves on {task}: look for members whose return keeps rising while the dotted "
                "early-termination ratio falls.")
    for task in grid.tasks:
        _figure(md, out, _heatmap(grid, task, out),
                f"D^ρ between all members on {task}, on the union of their evaluation states; bright cells "
                "off the diagonal are pairs that act differently, dark blocks are near-copies.")

    md += ["## Motion strips", ""]
    if render is None:
        md += ["Motion strips were not rendered (`--no-render`).", ""]
    else:
        for pop in grid.all():
            strip, videos = _strip(pop, out, render, log)
            fired = ("; a red line marks where the constraint against the earlier members would have ended "
                     "the episode" if METHODS[pop.method].has_peers else "")
            _figure(md, out, strip,
                    f"{pop.task}, {pop.method.upper()}: one deterministic episode per member (its first evaluation "
                    f"episode), snapshots placed by the distance travelled: compare the gaits row by row{fired}.")
            if videos:
                md += ["Videos: " + ", ".join(f"[{v.stem}]({v.relative_to(out).as_posix()})" for v in videos), ""]
    report = out / "report.md"
    atomic_write_bytes(report, "\n".join(md).encode())
    log(f"written {report}")
    return report


# ---------------------------------------------------------------------------------------- command line
def _fail(message: str) -> NoReturn:
    print(f"ipd-report: error: {message}", file=sys.stderr)
    raise SystemExit(2)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the usage itself is in --help)."""

    def error(self, message: str) -> NoReturn:
        _fail(message)


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The ``ipd-report`` argument parser (every flag documented)."""
    p = _Parser(
        prog="ipd-report",
        description="Write the report of a grid of population runs (RUN_DIR/<task>/<method>/): Table 1, "
        "the paper's figures, motion strips and what the numbers show.",
    )
    p.add_argument("run_dir", type=Path, help="grid directory, RUN_DIR/<task>/<method>/ (as ipd-reproduce writes)")
    p.add_argument("--out", type=Path, default=None, help="report folder (default: RUN_DIR/report)")
    p.add_argument("--no-render", action="store_true", help="skip the motion strips (no off-screen rendering)")
    p.add_argument("--videos", action="store_true", help="also write a video of each member's episode")
    p.add_argument("--video-format", choices=("mp4", "gif"), default="mp4", help="format of --videos (default: mp4)")
    p.add_argument("--snapshots", type=_positive, default=8, help="most snapshots per member in a motion strip (default: 8)")
    p.add_argument("--max-steps", type=_positive, default=None,
                   help="stop each rendered episode after this many steps (default: the task's time limit)")
    return p


def main(argv: Sequence[str] | None = None) -> None:
    """Run ``ipd-report``; exits with status 2 and a one-line message on bad input.

    :param argv: the arguments (default: ``sys.argv[1:]``).
    """
    args = build_parser().parse_args(argv)
    if args.no_render and args.videos:
        _fail("--videos needs rendering: drop --no-render")
    render = None if args.no_render else RenderSettings(
        snapshots=args.snapshots, max_steps=args.max_steps, videos=args.videos, video_format=args.video_format)
    out = args.out if args.out is not None else args.run_dir / "report"
    from .rendering import RenderError

    try:
        write_report(args.run_dir, out, render=render)
    except (GridError, RenderError) as exc:
        _fail(str(exc))


if __name__ == "__main__":
    main()
