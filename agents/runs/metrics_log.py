"""``metrics.csv``: one row per PPO iteration of every member, appended as training goes."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from ..methods import method_metrics
from .run_dir import RunWriteError, write_file

__all__ = ["METRIC_FIELDS", "MetricsLog"]

METRIC_FIELDS = [
    "member",
    "iteration",
    "global_step",
    "episode_return_mean",
    "episode_length_mean",
    "episodes",
    "early_ratio",
    "would_be_early_ratio",
    "uniqueness_mean",
    "sps",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clipfrac",
    "explained_variance",
    "learning_rate",
    *method_metrics(),  # each method's own columns (lagrange_multiplier), empty in other methods' rows
]


class MetricsLog:
    """``metrics.csv``: appended row by row, trimmed to the checkpoint on resume.

    :param path: the file; created with its header if missing.
    """

    def __init__(self, path: Path):
        self.path = path
        if not path.exists():
            write_file(path, (",".join(METRIC_FIELDS) + "\n").encode())

    def trim(self, member: int, last_iteration: int) -> None:
        """Drop rows of ``member`` after ``last_iteration``, of later members, and any half-written line.

        :param member: the member about to (re)start training.
        :param last_iteration: the iteration its checkpoint reached (0 without one).
        """
        self._write([row for row in self._complete_rows() if _keep(row, member, last_iteration)])

    def rows(self, member: int) -> bytes:
        """The rows of ``member`` as CSV (with the header)."""
        return _csv([row for row in self._complete_rows() if row["member"] == str(member)])

    def take(self, member: int) -> None:
        """Remove the rows of ``member`` (an attempt set aside, after :meth:`rows` has kept them)."""
        self._write([row for row in self._complete_rows() if row["member"] != str(member)])

    def restore(self, member: int, data: bytes) -> None:
        """Replace the rows of ``member`` by ``data`` (from :meth:`rows`): the attempt brought back."""
        kept = [row for row in self._complete_rows() if row["member"] != str(member)]
        back = [row for row in csv.DictReader(io.StringIO(data.decode())) if row["member"] == str(member)]
        self._write(kept + back)

    def _write(self, rows: list[dict[str, str]]) -> None:
        write_file(self.path, _csv(rows))

    def append(self, row: dict[str, Any]) -> None:
        """Write one iteration's row (floats with 6 significant digits; unknown keys ignored).

        :raises RunWriteError: the write failed; a half-written line is dropped by :meth:`trim` on resume.
        """
        try:
            with open(self.path, "a", newline="") as fh:
                csv.DictWriter(fh, METRIC_FIELDS, extrasaction="ignore").writerow(
                    {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}
                )
        except OSError as exc:
            raise RunWriteError(self.path, exc) from exc

    def _complete_rows(self) -> list[dict[str, str]]:
        with open(self.path, newline="") as fh:
            return [row for row in csv.DictReader(fh) if None not in row and None not in row.values()]


def _csv(rows: list[dict[str, str]]) -> bytes:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, METRIC_FIELDS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue().encode()


def _keep(row: dict[str, str], member: int, last_iteration: int) -> bool:
    try:
        row_member, iteration = int(row["member"]), int(row["iteration"])
    except ValueError:
        return False  # a line cut by a crash
    if row_member == member:
        return iteration <= last_iteration
    return row_member < member
