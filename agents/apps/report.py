"""Command line of ``ipd-report`` (also ``scripts/report.py``): the report of a grid of population runs.

    ipd-report runs/repro --out runs/repro/report

The report itself is :func:`agents.reporting.report.write_report`; a sweep's grid (its
``grid.json`` lists several thresholds or start steps) gets a report per cell and the cells side
by side (:func:`agents.reporting.sweep.write_sweep_report`). Bad input is one line on
stderr and exit status 2.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import NoReturn, Sequence

from ..reporting.behaviour import GAIT_EPISODES
from ..reporting.own_constraint import CONSTRAINT_EPISODES
from ..reporting.report import RenderSettings, write_report
from ..reporting.sweep import is_sweep, write_sweep_report
from ..runs.grid_results import GridResultsError
from .arguments import non_negative_int, positive_int
from .command import OneLineParser, fail, guarded
from .extras import require
from .outputs import OutputError, check_output_folder

__all__ = ["build_parser", "main"]

PROG = "ipd-report"


def _fail(message: str) -> NoReturn:
    fail(PROG, message)


def build_parser() -> argparse.ArgumentParser:
    """The ``ipd-report`` argument parser (every flag documented)."""
    p = OneLineParser(
        prog=PROG,
        description="Write the report of a grid of population runs (RUN_DIR/<task>/<method>/): Table 1, "
        "the paper's figures, motion strips and what the numbers show. For a sweep (ipd-reproduce with several "
        "--threshold or --start-step values), a report per cell in OUT/<cell>/ and sweep.md, sweep.csv and "
        "sweep_<task>.png: the cells' return against their relative state diversity.",
    )
    p.add_argument("run_dir", type=Path, help="grid directory, RUN_DIR/<task>/<method>/ (as ipd-reproduce writes)")
    p.add_argument("--out", type=Path, default=None, help="report folder (default: RUN_DIR/report)")
    p.add_argument("--no-render", action="store_true", help="skip the motion strips (no off-screen rendering)")
    p.add_argument("--videos", action="store_true", help="also write a video of each member's episode")
    p.add_argument("--video-format", choices=("mp4", "gif"), default="mp4", help="format of --videos (default: mp4)")
    p.add_argument("--snapshots", type=positive_int, default=8, help="most snapshots per member in a motion strip (default: 8)")
    p.add_argument("--max-steps", type=positive_int, default=None,
                   help="stop each rendered episode after this many steps (default: the task's time limit)")
    p.add_argument("--gait-episodes", type=non_negative_int, default=GAIT_EPISODES,
                   help="episodes per member for gait descriptors that summary.json lacks; 0 skips them "
                   f"(default: {GAIT_EPISODES})")
    p.add_argument("--constraint-episodes", type=non_negative_int, default=CONSTRAINT_EPISODES,
                   help="episodes per member with peers of its mean action under its own constraint, the peers it "
                   f"trained against watching; 0 skips them (default: {CONSTRAINT_EPISODES})")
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
    from ..reporting.rendering import RenderError

    with guarded(PROG):
        try:
            if is_sweep(args.run_dir):
                write_sweep_report(args.run_dir, out, write_cell=lambda cell, cell_out: write_report(
                    cell, cell_out, render=render, gait_episodes=args.gait_episodes,
                    constraint_episodes=args.constraint_episodes))
            else:
                write_report(args.run_dir, out, render=render, gait_episodes=args.gait_episodes,
                             constraint_episodes=args.constraint_episodes)
        except (GridResultsError, RenderError) as exc:
            _fail(str(exc))


if __name__ == "__main__":
    main()
