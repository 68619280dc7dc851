"""The report of a grid of population runs: the paper's Table 1, its figures and what they show.

    ipd-report runs/repro --out runs/repro/report

reads ``RUN_DIR/<task>/<method>/`` (see :mod:`agents.reporting.grid_runs`) and writes
``report.md``, ``table1.csv`` and PNG figures to the report folder:

* **Table 1** (:mod:`agents.reporting.table1`): per task and method, the members'
  deterministic evaluation return (mean ± std over members), the success rate and relative
  uniqueness against the task's plain-PPO population, and the training early-termination ratio;
* **Fig. 3** relative uniqueness against return, **Fig. 5** box plots of the returns, the
  learning curves, a ``D^rho`` heatmap per task on the pooled evaluation states, and motion
  strips (paper Fig. 2) rendered off-screen (:mod:`agents.reporting.rendering`);
* a paragraph per task, from the numbers, saying whether IPD meets the paper's bar.

The figures are drawn by :mod:`agents.reporting.figures` from plain numbers.

Bad input is one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn, Sequence

import numpy as np

from ipd_zoo.core.distances import uniqueness_matrix
from ipd_zoo.store.atomic import atomic_write_bytes

from ..arguments import positive_int
from ..extras import require
from ..methods import METHODS
from .command import OneLineParser, fail, guarded
from .evaluation import evaluate_policy, evaluation_seed
from .grid_runs import BASELINE, Grid, GridError, PopulationRuns, load_grid
from .measures import rolling_mean
from .outputs import OutputError, check_output_folder
from .table1 import (
    WINDOW,
    TableRow,
    settings_lines,
    table_csv,
    table_markdown,
    table_notes,
    table_rows,
    what_it_shows,
)

__all__ = ["RenderSettings", "pooled_uniqueness", "write_report", "build_parser", "main", "MAX_POOLED_STATES"]

#: At most this many pooled states for a task's heatmap, an equal share from every member.
MAX_POOLED_STATES = 6000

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


# ---------------------------------------------------------------------------------------- figures
def _fig3(grid: Grid, rows: Sequence[TableRow], out: Path) -> Path:
    from . import figures  # matplotlib: only when a report is drawn (--help needs none)
    points = {t: {} for t in grid.tasks}
    for r in rows:
        points[r.task][r.method] = (r.member_relative_uniqueness, r.member_returns)
    notes = {t: f"no {BASELINE} population: relative uniqueness is undefined" for t in grid.tasks
             if grid.baseline(t) is None}
    return figures.uniqueness_vs_return(points, out / "fig3_uniqueness_vs_return.png", notes=notes)


def _fig5(grid: Grid, rows: Sequence[TableRow], out: Path) -> Path:
    from . import figures  # matplotlib: only when a report is drawn (--help needs none)
    returns = {t: {} for t in grid.tasks}
    for r in rows:
        returns[r.task][r.method] = r.member_returns
    return figures.return_boxes(returns, out / "fig5_return_boxes.png")


def _curves(grid: Grid, task: str, out: Path) -> Path:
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
                early_ratio=rolling_mean([r["early_ratio"] for r in rows], WINDOW),
            ))
        panels[f"{task} / {method.upper()}"] = curves
    return figures.learning_curves(panels, out / f"learning_curves_{task}.png",
                                   title=f"{task}: training return per member (solid) and the members' "
                                   "early-termination ratio (dotted)", window=WINDOW)


def _heatmap(grid: Grid, task: str, out: Path) -> Path:
    from . import figures  # matplotlib: only when a report is drawn (--help needs none)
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
    from . import figures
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
    atomic_write_bytes(out / "table1.csv", table_csv(rows))

    md = [f"# Population report: {grid.path}", "", "## Table 1", ""]
    md += settings_lines(grid, rows) + [""] + table_markdown(rows) + [""]
    notes = table_notes(grid, rows)
    if notes:
        md += ["Notes:", ""] + [f"- {n}" for n in notes] + [""]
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
PROG = "ipd-report"


def _fail(message: str) -> NoReturn:
    fail(PROG, message)


def build_parser() -> argparse.ArgumentParser:
    """The ``ipd-report`` argument parser (every flag documented)."""
    p = OneLineParser(
        prog=PROG,
        description="Write the report of a grid of population runs (RUN_DIR/<task>/<method>/): Table 1, "
        "the paper's figures, motion strips and what the numbers show.",
    )
    p.add_argument("run_dir", type=Path, help="grid directory, RUN_DIR/<task>/<method>/ (as ipd-reproduce writes)")
    p.add_argument("--out", type=Path, default=None, help="report folder (default: RUN_DIR/report)")
    p.add_argument("--no-render", action="store_true", help="skip the motion strips (no off-screen rendering)")
    p.add_argument("--videos", action="store_true", help="also write a video of each member's episode")
    p.add_argument("--video-format", choices=("mp4", "gif"), default="mp4", help="format of --videos (default: mp4)")
    p.add_argument("--snapshots", type=positive_int, default=8, help="most snapshots per member in a motion strip (default: 8)")
    p.add_argument("--max-steps", type=positive_int, default=None,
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
    require(PROG, "report", "matplotlib")
    if args.videos and args.video_format == "mp4":
        require(PROG, "render", "imageio_ffmpeg")
    out = args.out if args.out is not None else args.run_dir / "report"
    try:  # before the grid is read and drawn: a wrong --out fails at once
        check_output_folder(out, "--out" if args.out is not None else "report folder")
    except OutputError as exc:
        _fail(str(exc))
    from .rendering import RenderError

    with guarded(PROG):
        try:
            write_report(args.run_dir, out, render=render)
        except (GridError, RenderError) as exc:
            _fail(str(exc))


if __name__ == "__main__":
    main()
