"""Status lines of a grid: one per population, read from the tail of its ``metrics.csv``.

The driver does not hear from the populations while they train: each writes one row per PPO
iteration to ``metrics.csv`` (``member, iteration, global_step, episode_return_mean,
early_ratio, ...``), and the driver reads the file's last complete row every few seconds.
In a terminal the lines are tqdm bars, redrawn in place; otherwise a line is printed when a
population's status changes, at most once per refresh.
"""

from __future__ import annotations

import csv
import io
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Iterable

from ..runs.run_dir import RunDirectory

__all__ = ["PopulationStatus", "last_row", "StatusBoard", "format_steps"]

_TAIL_BYTES = 16384


def last_row(metrics: Path) -> dict[str, str] | None:
    """The last complete row of ``metrics.csv`` (``None`` if there is none yet).

    :param metrics: the file; may be missing, being appended to, or cut by a crash.
    """
    try:
        with open(metrics, "rb") as fh:
            header = fh.readline().decode(errors="replace").strip().split(",")
            fh.seek(0, io.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - _TAIL_BYTES))
            tail = fh.read().decode(errors="replace")
    except OSError:
        return None
    for line in reversed(tail.splitlines()):
        values = next(csv.reader([line]), [])
        if len(values) == len(header) and values != header and all(v != "" for v in values[:3]):
            return dict(zip(header, values))
    return None


def format_steps(n: float) -> str:
    """``1234567`` -> ``1.23M``."""
    for unit, scale in (("M", 1e6), ("k", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g}{unit}"
    return f"{n:.0f}"


def _number(text: str | None) -> float:
    try:
        return float(text) if text not in (None, "") else math.nan
    except ValueError:
        return math.nan


@dataclass
class PopulationStatus:
    """What the driver knows of one population."""

    task: str
    method: str
    members: int
    steps_per_member: int
    """whole PPO iterations x batch: what a member really trains"""
    directory: Path
    state: str = "queued"
    """queued, running, done, finished earlier, failed"""
    member: int = 0
    """members begun (1-based once training started)"""
    steps: int = 0
    """steps trained by the whole population"""
    last_return: float = math.nan
    early_ratio: float = math.nan
    cell: str = ""
    """the sweep cell, e.g. ``r0=0.6,tS=100`` (``""``: no sweep)"""

    @property
    def total_steps(self) -> int:
        return self.members * self.steps_per_member

    @property
    def label(self) -> str:
        return f"{self.task} {self.method}" + (f" {self.cell}" if self.cell else "")

    def refresh(self) -> None:
        """Read the population's last metrics row."""
        row = last_row(RunDirectory(self.directory).metrics)
        if row is None:
            return
        member = int(_number(row.get("member")))
        self.member = member + 1
        self.steps = member * self.steps_per_member + int(_number(row.get("global_step")))
        self.last_return = _number(row.get("episode_return_mean"))
        self.early_ratio = _number(row.get("early_ratio"))

    def details(self) -> str:
        """``member k/N, ret R, early E`` (what is known so far)."""
        parts = [self.state, f"member {self.member}/{self.members}"]
        if math.isfinite(self.last_return):
            parts.append(f"return {self.last_return:.0f}")
        if math.isfinite(self.early_ratio):
            parts.append(f"early {self.early_ratio:.2f}")
        return ", ".join(parts)

    def line(self) -> str:
        """One plain status line."""
        return (f"{self.label:<28} {format_steps(self.steps):>6}/{format_steps(self.total_steps):<6} steps  "
                f"{self.details()}")


class StatusBoard:
    """Shows the populations' status: tqdm bars in a terminal, plain lines elsewhere.

    :param statuses: one per population, in display order.
    :param stream: where to write (default stdout).
    :param bars: tqdm bars (default: when ``stream`` is a terminal).
    """

    def __init__(self, statuses: Iterable[PopulationStatus], stream: IO[str] | None = None, bars: bool | None = None):
        self.statuses = list(statuses)
        self.stream = stream or sys.stdout
        self.bars = self.stream.isatty() if bars is None else bars
        self._shown: dict[str, str] = {}
        self._tqdm: list[Any] = []
        if self.bars:
            from tqdm import tqdm

            width = max(len(s.label) for s in self.statuses) if self.statuses else 10
            self._tqdm = [
                tqdm(total=s.total_steps, desc=f"{s.label:<{width}}", unit="step", unit_scale=True,
                     position=i, leave=True, file=self.stream, dynamic_ncols=True)
                for i, s in enumerate(self.statuses)
            ]

    def update(self) -> None:
        """Read every population's metrics and redraw (or print the lines that changed)."""
        for i, status in enumerate(self.statuses):
            if status.state not in ("queued",):
                status.refresh()
            if self.bars:
                bar = self._tqdm[i]
                bar.n = min(status.steps, status.total_steps)
                bar.set_postfix_str(status.details(), refresh=False)
                bar.refresh()
            else:
                line = status.line()
                key = f"{status.label}"
                if self._shown.get(key) != line:
                    print(line, file=self.stream, flush=True)
                    self._shown[key] = line

    def close(self) -> None:
        """Final redraw; leave the bars on screen."""
        self.update()
        for bar in self._tqdm:
            bar.close()
