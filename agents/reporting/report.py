"""The report of a grid of population runs: the paper's Table 1, its figures and what they show.

    ipd-report runs/repro --out runs/repro/report

reads ``RUN_DIR/<task>/<method>/`` (see :mod:`agents.runs.grid_results`) and writes
``report.md``, ``table1.csv``, ``members.csv``, ``comparisons.csv``,
``distances_<task>.npz`` and PNG figures to the report folder:

* **Table 1** (:mod:`agents.reporting.table1`): per task and method, the members'
  deterministic evaluation return (mean ± population std over members), the success rate and
  relative uniqueness against the task's plain-PPO population, and the training
  early-termination ratio;
* **both forms of every figure with intervals** (:mod:`agents.reporting.verdicts`): return as
  final training performance and as evaluation of the kept checkpoint, uniqueness min and
  mean by action and by state, success by the project's and by the official rule, each with
  a bootstrap 95 % interval over members and, against PPO, a permutation test;
* **behaviour** (:mod:`agents.reporting.behaviour`): state distances, their noise floor and
  gait descriptors; ``members.csv`` holds every member's figures
  (:mod:`agents.reporting.members_table`), the npz files the pooled distance matrices;
* **Fig. 3** relative uniqueness against return, **Fig. 5** box plots of the returns, the
  learning curves, a ``D^rho`` and a state-distance heatmap per task, the behaviour map,
  and motion strips (paper Fig. 2) rendered off-screen (:mod:`agents.reporting.rendering`);
* a paragraph per task: each method against PPO, "above", "indistinguishable" or "below" on
  the intervals.

Without the population stores (a grid copied without ``population/``) the figures that need
the policies are left out and the report says so.

The figures are drawn by :mod:`agents.reporting.figures` from plain numbers.

Bad input is one line on stderr and exit status 2.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ipd_zoo.fileio.atomic import atomic_write_bytes

from ..methods import METHODS
from .behaviour import GAIT_EPISODES, MAX_POOLED_STATES, TaskBehaviour, pooled_uniqueness, task_behaviour
from ..evaluation.rollouts import evaluation_seed
from ..runs.grid_results import BASELINE, GridResults, GridResultsError, PopulationRuns, load_grid
from ..runs.run_dir import RunDirectory
from ..evaluation.measures import FINAL_EPISODES, OFFICIAL_EARLY_LIMIT, early_column, rolling_mean
from .members_table import MEMBER_FIELDS, distances_npz, member_records, members_csv
from ..runs.member_record import TRAINED_AGAINST, PeerRecordError, recorded_constraint, recorded_peers
from .own_constraint import CONSTRAINT_EPISODES, own_constraint_checks, own_constraint_table
from .table1 import (
    WINDOW,
    TableRow,
    settings_lines,
    table_csv,
    table_markdown,
    table_notes,
    table_rows,
)
from .verdicts import Comparison, comparisons, comparisons_csv, descriptor_table, interval_table, verdict_paragraphs

__all__ = ["RenderSettings", "pooled_uniqueness", "write_report", "MAX_POOLED_STATES"]

# ---------------------------------------------------------------------------------------- figures
def _fig3(grid: GridResults, rows: Sequence[TableRow], found: Sequence[Comparison], out: Path) -> Path:
    from . import figures  # matplotlib: only when a report is drawn (--help needs none)
    points = {t: {} for t in grid.tasks}
    for r in rows:
        points[r.task][r.method] = (r.member_relative_uniqueness, r.member_returns)
    notes = {t: f"no {BASELINE} population: relative uniqueness is undefined" for t in grid.tasks
             if grid.baseline(t) is None}
    # Each population's mean with its intervals: x the relative (action, mean) uniqueness, y the return.
    by = {(c.task, c.method, c.quantity.key): c for c in found}
    intervals: dict[str, dict] = {t: {} for t in grid.tasks}
    for (task, method, key), c in by.items():
        ret = by.get((task, method, "eval_return"))
        if key != "action_uniqueness_mean" or ret is None:
            continue
        if method == BASELINE:  # PPO over itself: 1, its interval the members' spread around their mean
            x = (1.0, c.value.low / c.value.estimate, c.value.high / c.value.estimate) if c.value.estimate else None
        else:
            x = (c.against.estimate, c.against.low, c.against.high) if c.against else None
        if x is not None:
            intervals[task][method] = (x, (ret.value.estimate, ret.value.low, ret.value.high))
    return figures.uniqueness_vs_return(points, out / "fig3_uniqueness_vs_return.png", notes=notes,
                                        intervals=intervals)


def _fig5(grid: GridResults, rows: Sequence[TableRow], out: Path) -> Path:
    from . import figures  # matplotlib: only when a report is drawn (--help needs none)
    returns = {t: {} for t in grid.tasks}
    for r in rows:
        returns[r.task][r.method] = r.member_returns
    return figures.return_boxes(returns, out / "fig5_return_boxes.png")


def _curves(grid: GridResults, task: str, out: Path) -> Path:
    from . import figures  # matplotlib: only when a report is drawn (--help needs none)
    panels = {}
    for method, pop in grid.populations[task].items():
        curves = []
        for m in pop.members:
            rows = pop.member_rows(m["index"])
            curves.append(figures.MemberCurve(
                label=f"m{m['index']}",
                steps=np.array([float(r["global_step"]) for r in rows]),
                returns=rolling_mean([r["episode_return_mean"] for r in rows], WINDOW),
                # a method that only measures the constraint ends no episode: its would-be ratio is the one to see
                early_ratio=rolling_mean([r.get(early_column(rows)) for r in rows], WINDOW),
            ))
        panels[f"{task} / {method.upper()}"] = curves
    return figures.learning_curves(panels, out / f"learning_curves_{task}.png",
                                   title=f"{task}: training return per member (solid) and the members' "
                                   "early-termination ratio (dotted)", window=WINDOW)


def _heatmaps(behaviour: TaskBehaviour, out: Path) -> list[tuple[Path, str]]:
    """The task's pooled action-distance and state-distance heatmaps, those that were measured."""
    from . import figures  # matplotlib: only when a report is drawn (--help needs none)
    task, drawn = behaviour.task, []
    if behaviour.action is not None:
        path = figures.uniqueness_heatmap(behaviour.action, behaviour.labels, behaviour.groups,
                                          out / f"uniqueness_{task}.png", metric=behaviour.metric,
                                          title=f"{task}: D^ρ between members on the pooled evaluation states")
        drawn.append((path, f"D^ρ between all members on {task}, on the union of their evaluation states; bright "
                            "cells off the diagonal are pairs that act differently, dark blocks are near-copies."))
    if behaviour.state is not None:
        floor = behaviour.noise_floor
        path = figures.uniqueness_heatmap(behaviour.state, behaviour.labels, behaviour.groups,
                                          out / f"state_distance_{task}.png", metric=behaviour.metric,
                                          title=f"{task}: state distance (RBF-MMD) between members",
                                          label="MMD between evaluation state distributions")
        drawn.append((path, f"State distance between all members on {task} (RBF-MMD in the state space standardised "
                            f"by {'the PPO population' if behaviour.space_source == 'ppo' else 'all members'}); "
                            + (f"the noise floor is {floor:.3f}: " if floor is not None else "")
                            + "bright cells are pairs that go to different states."))
    return drawn


def _behaviour_map(behaviours: Sequence[TaskBehaviour], out: Path) -> Path | None:
    from . import figures  # matplotlib: only when a report is drawn (--help needs none)
    points = {}
    for b in behaviours:
        by_method: dict[str, list] = {}
        for method, d in zip(b.methods, b.descriptors):
            if d is not None:
                by_method.setdefault(method, []).append(d)
        if by_method:
            points[b.task] = by_method
    return figures.behaviour_map(points, out / "behaviour_map.png") if points else None


def _noise_sentences(behaviours: Sequence[TaskBehaviour]) -> dict[str, str]:
    """Per task: the state distance's noise floor, and where the members' distances lie against it."""
    out = {}
    for b in behaviours:
        if b.state is None or b.noise_floor is None:
            continue
        n = len(b.labels)
        off = b.state[~np.eye(n, dtype=bool)] if n > 1 else np.zeros(0)
        below = int(np.sum(off <= b.noise_floor) // 2)
        out[b.task] = (f"State noise floor (the same policy under other evaluation seeds, {len(b.noise_floors)} "
                       f"members): {b.noise_floor:.3f}; {below} of {n * (n - 1) // 2} member pairs lie at or below it"
                       + (f", the closest pair at {off.min():.3f}." if len(off) else "."))
    return out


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


def _strip(pop: PopulationRuns, out: Path, settings: RenderSettings, log) -> tuple[Path, list[Path]]:
    """One episode per member (its first evaluation episode), a motion strip of them, videos if asked."""
    from . import figures
    from .rendering import motion_strip, record_episode, write_video

    store = pop.store()
    members = pop.store_members(store)
    has_peers = METHODS[pop.method].has_peers
    episodes, videos, derived = [], [], []
    for member in members:
        # Against the peers it trained with (seeded ones included): the strip marks where its
        # constraint would have fired. Members frozen before that record: the earlier members.
        try:
            peers = recorded_peers(member, store) if has_peers else []
        except PeerRecordError as exc:
            raise GridResultsError(str(exc)) from None
        if peers is None:
            derived.append(member.name)
            peers = [m.policy for m in members if m.index < member.index]
        episode = record_episode(
            member.policy, pop.task, seed=evaluation_seed(member.metadata.get("seed", member.index)),
            max_steps=settings.max_steps, width=settings.width, height=settings.height,
            every=1 if settings.videos else settings.strip_every, peers=peers,
            threshold=pop.summary.get("threshold") if peers else None,
            constraint=recorded_constraint(member) if peers else None,
        )
        episodes.append(episode)
        if settings.videos:
            videos.append(write_video(episode.frames, out / "videos" / pop.task / pop.method /
                                      f"{member.name}.{settings.video_format}", fps=episode.fps))
        log(f"rendered {pop.label} {member.name}: return {episode.episode_return:.0f}, {episode.length} steps")
    if derived:
        log(f"{pop.label}: {', '.join(derived)} record no {TRAINED_AGAINST} (frozen by an older version): "
            "measured against the earlier members of their store")
    strip = motion_strip(episodes, out / f"motion_{pop.task}_{pop.method}.png",
                         labels=[f"m{m.index}" for m in members], snapshots=settings.snapshots, max_width=2000,
                         title=f"{pop.task}, {pop.method.upper()}: one episode per member")
    atomic_write_bytes(strip, figures.compact_png(strip.read_bytes()))  # rendered frames: palette keeps it small
    return strip, videos


# ---------------------------------------------------------------------------------------- the report
def _definitions() -> list[str]:
    """What each column of the interval table is, exactly."""
    return [
        f"- **Return, final training (paper)**: a member's mean training return over its last {FINAL_EPISODES} "
        f"finished training episodes (the trailing whole PPO iterations holding at least {FINAL_EPISODES}, "
        "episode-weighted, from metrics.csv). **Return, evaluation**: the deterministic evaluation return of the "
        "kept checkpoint (summary.json). Returns are compared with PPO as the difference of the population means.",
        "- **Relative uniqueness**: a population's mean member uniqueness over PPO's. *min (Definition 2)*: a "
        "member's distance to the nearest other member of its population; *mean*: to the others on average. "
        "*action*: D^ρ on the member's own evaluation states (summary.json); *state*: RBF-MMD between the "
        "members' evaluation state distributions, in the state space standardised by the task's PPO population; "
        "*gait*: the Euclidean distance between the members' gait descriptors (below), each descriptor divided by "
        "its standard deviation over all the task's members in this report (so a gait ratio depends on which "
        "populations are reported together: compare it within one report).",
        f"- **Success, project's rule**: the member's {WINDOW}-iteration rolling training return reaches, at any "
        "point, the mean final rolling training return of the task's PPO members. **Success, official rule**: its "
        f"last iteration's training return beats the mean over PPO members of their final training return (last "
        f"{FINAL_EPISODES} episodes) and that iteration's early-termination ratio is below {OFFICIAL_EARLY_LIMIT:g} "
        "(the would-be ratio of the methods that only measure the constraint, where metrics.csv logs it).",
        "- Cells are the mean over members with a percentile-bootstrap 95 % interval over members "
        "(10,000 resamples, seed 0); a method's uniqueness cell is the ratio to PPO's with its interval, both "
        "populations resampled. Table 1's ± is the population std over members (ddof 0), not an interval.",
    ]


def _figure(lines: list[str], out: Path, path: Path, caption: str) -> None:
    """Embed the figure with its caption (the alt text is the file's name)."""
    lines += [f"![{path.stem}]({path.relative_to(out).as_posix()})", "", f"*{caption}*", ""]


def write_report(
    run_dir: Path | str,
    out: Path | str,
    *,
    render: RenderSettings | None = None,
    gait_episodes: int = GAIT_EPISODES,
    constraint_episodes: int = CONSTRAINT_EPISODES,
    log=print,
) -> Path:
    """Write ``report.md``, ``table1.csv``, ``members.csv``, ``comparisons.csv``, the distance
    matrices and the figures of the grid in ``run_dir`` to ``out``.

    :param run_dir: the grid directory ``RUN_DIR/<task>/<method>/``.
    :param out: the report folder (created).
    :param render: motion-strip settings; ``None`` skips the motion strips (``--no-render``).
    :param gait_episodes: episodes per member for gait descriptors that ``summary.json`` lacks (0: none).
    :param constraint_episodes: episodes per member with peers of its mean action under its own
        constraint (0: not measured).
    :param log: where progress lines go.
    :returns: the path of ``report.md``.
    :raises GridResultsError: the run directory cannot be reported on.
    :raises agents.reporting.rendering.RenderError: rendering was asked for and cannot work here.
    """
    grid = load_grid(run_dir)
    out = Path(out)
    if render is not None:
        from .rendering import check_gl

        check_gl()  # before anything is written: a missing GL library fails the report at once
    rows = table_rows(grid)
    behaviours = [task_behaviour(grid, task, gait_episodes=gait_episodes, log=log) for task in grid.tasks]
    records = member_records(grid, behaviours, own_constraint_checks(grid, constraint_episodes, log=log))
    found = comparisons(records)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out / "table1.csv", table_csv(rows))
    atomic_write_bytes(out / "members.csv", members_csv(records))
    atomic_write_bytes(out / "comparisons.csv", comparisons_csv(found))
    for b in behaviours:
        atomic_write_bytes(out / f"distances_{b.task}.npz", distances_npz(b))

    md = [f"# Population report: {grid.path}", "", "## Table 1", ""]
    md += settings_lines(grid, rows) + [""] + table_markdown(rows) + [""]
    notes = table_notes(grid, rows) + [n for b in behaviours for n in b.notes]
    if notes:
        md += ["Notes:", ""] + [f"- {n}" for n in dict.fromkeys(notes)] + [""]
    md += ["The same table, in full precision: [table1.csv](table1.csv).", ""]
    md += ["## Both forms, with intervals", ""] + _definitions() + [""] + interval_table(found) + [""]
    md += ["Every member's figures: [members.csv](members.csv); every interval, comparison and verdict: "
           "[comparisons.csv](comparisons.csv); the pooled action, state and gait distance matrices, in the "
           "order of members.csv: " + ", ".join(f"[distances_{b.task}.npz](distances_{b.task}.npz)" for b in behaviours)
           + ".", ""]
    names = list(dict.fromkeys(k for r in records for k in r if k not in MEMBER_FIELDS))
    gaits = descriptor_table(records, names)
    if gaits:
        md += ["## Gaits", "", "Gait descriptors from the simulator (MuJoCo foot contacts: the fraction of steps each "
               "foot touches the floor; torso height in m and pitch in rad; forward velocity in m/s; the dominant "
               "stride frequency of the first foot's contact in Hz), mean over members [bootstrap 95 % interval]; "
               "each member's are in members.csv and the behaviour map below.", ""] + gaits + [""]
    obeys = own_constraint_table(records)
    if obeys:
        md += ["## The kept policies under their own constraint", "",
               "Training ends episodes on the member's *sampled* actions; the member is kept and judged by its "
               "*mean* action. Here each member's mean action plays its evaluation seeds again with the peers it "
               f"trained against watching, under the constraint it trained under ({constraint_episodes} episodes; "
               "enforced for every method, so for those that only measure it this is the share it *would* end; "
               "an episode's return counts up to where the constraint ended it). A member whose episodes its "
               "constraint ends is not unique by the rule it trained under, whatever its plain return. Means "
               "over members [bootstrap 95 % interval]; each member's are in members.csv.", ""] + obeys + [""]
    md += ["## What this shows", ""]
    md += ["Each verdict is read off a 95 % interval: **above** or **below** when the whole interval of the "
           "difference (returns) or ratio (uniqueness) lies on one side of PPO's level, else **indistinguishable**; "
           "p is the exact permutation test of the members' values against PPO's.", ""]
    md += [p + "\n" for p in verdict_paragraphs(found, _noise_sentences(behaviours))]

    md += ["## Figures", ""]
    _figure(md, out, _fig3(grid, rows, found, out),
            "Fig. 3: each member's relative uniqueness against its evaluation return; squares are each population's "
            "mean with its 95 % intervals, grey bands PPO's own spread; look for a square whose interval lies right "
            "of the dashed PPO line.")
    _figure(md, out, _fig5(grid, rows, out),
            "Fig. 5: the spread of the members' evaluation returns per method; compare each box with PPO's.")
    for task in grid.tasks:
        _figure(md, out, _curves(grid, task, out),
                f"Learning curves on {task}: look for members whose return keeps rising while the dotted "
                "early-termination ratio falls.")
    for b in behaviours:
        for path, caption in _heatmaps(b, out):
            _figure(md, out, path, caption)
    behaviour_map = _behaviour_map(behaviours, out)
    if behaviour_map is not None:
        _figure(md, out, behaviour_map,
                "Behaviour map: every member in gait-descriptor space (MuJoCo foot contacts, torso height and pitch, "
                "forward velocity, stride frequency); members of one method far apart are distinct gaits, "
                "a method's points inside PPO's cloud are gaits PPO finds by itself.")

    md += ["## Motion strips", ""]
    if render is None:
        md += ["Motion strips were not rendered (`--no-render`).", ""]
    else:
        from .rendering import MIN_TRAVEL

        for pop in grid.all():
            if not RunDirectory(pop.path).store.exists():  # a grid copied without its stores
                md += [f"{pop.label}: no motion strip (no population store: population/ was not kept).", ""]
                continue
            strip, videos = _strip(pop, out, render, log)
            fired = ("; a red line marks where the constraint against the earlier members would have ended "
                     "the episode" if METHODS[pop.method].has_peers else "")
            _figure(md, out, strip,
                    f"{pop.task}, {pop.method.upper()}: one deterministic episode per member (its first evaluation "
                    f"episode), snapshots placed by the distance travelled (spaced in time for a member that travels "
                    f"under {MIN_TRAVEL:g} m): compare the gaits row by row{fired}.")
            if videos:
                md += ["Videos: " + ", ".join(f"[{v.stem}]({v.relative_to(out).as_posix()})" for v in videos), ""]
    report = out / "report.md"
    atomic_write_bytes(report, "\n".join(md).encode())
    log(f"written {report}")
    return report


# ---------------------------------------------------------------------------------------- command line
