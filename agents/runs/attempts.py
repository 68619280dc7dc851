"""Members trained more than once (``--retry-below``): the attempts that missed the bar.

A member whose deterministic evaluation return is below ``--retry-below`` is trained again from
a fresh seed (:func:`~agents.training.seeds.attempt_seed`), up to ``--attempts`` times; the first
attempt that reaches the bar is kept, and if none does, the best of them. What each missed
attempt leaves, in ``attempts/`` of the run directory:

================================  ===========================================================
``member_NNN.json``               one entry per missed attempt, in order: ``attempt``, ``seed``,
                                  ``eval_return``, ``eval_return_std``, ``steps``, ``wall_time_s``
``member_NNN.attempt<a>.csv``     that attempt's ``metrics.csv`` rows, moved out so that
                                  ``metrics.csv`` holds the kept attempt's rows only
================================  ===========================================================

When every attempt misses, the best of them is kept but stays listed here too (the member's own
record, ``missed_attempts``, leaves it out). Each attempt keeps its own checkpoint (``checkpoints/member_NNN.pt`` for the first,
``member_NNN.attempt<a>.pt`` after), so the best one can still be frozen when every attempt
misses. The rows are written before the entry, and the entry before the rows leave
``metrics.csv``: a crash at any point resumes to the same state (an attempt whose entry is
missing is resumed from its last checkpoint, which has nothing left to train, and judged again).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .run_dir import RunDirectoryError, attempt_name, write_file, write_json

__all__ = ["AttemptLog"]

#: How to start a member over when its record is broken (its attempts' files all go).
_AFRESH = ("to train {name} afresh, remove attempts/{name}.*, checkpoints/{name}.pt and "
           "checkpoints/{name}.attempt*.pt, and its rows of metrics.csv")

_KEYS = ("attempt", "seed", "eval_return", "eval_return_std", "steps", "wall_time_s")


class AttemptLog:
    """The missed attempts of a run's members.

    :param folder: the run's ``attempts/`` folder (created on the first write).
    """

    def __init__(self, folder: Path):
        self.folder = folder

    def missed(self, name: str) -> list[dict[str, Any]]:
        """The missed attempts of member ``name`` so far, in order (empty if none).

        :raises RunDirectoryError: the record is unreadable or malformed.
        """
        path = self.folder / f"{name}.json"
        if not path.exists():
            return []
        try:
            entries = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise RunDirectoryError(f"{path} is corrupt ({exc}); {_AFRESH.format(name=name)}") from None
        if not isinstance(entries, list) or any(
            not isinstance(e, dict) or set(e) != set(_KEYS) or e["attempt"] != i for i, e in enumerate(entries)
        ):
            raise RunDirectoryError(f"{path} is not a list of attempts 0, 1, ... with keys {', '.join(_KEYS)}; "
                                    f"{_AFRESH.format(name=name)}")
        return entries

    def record(self, name: str, entry: dict[str, Any], rows: bytes) -> None:
        """Add a missed attempt: its rows first, then its entry (see the module's note on crashes).

        :param name: the member.
        :param entry: the attempt's figures (the keys of the module's table).
        :param rows: its ``metrics.csv`` rows (:meth:`~agents.runs.metrics_log.MetricsLog.take`'s form).
        """
        entries = [e for e in self.missed(name) if e["attempt"] != entry["attempt"]]
        self.folder.mkdir(parents=True, exist_ok=True)
        write_file(self.rows_path(name, entry["attempt"]), rows)
        write_json(self.folder / f"{name}.json", entries + [{k: entry[k] for k in _KEYS}])

    def rows(self, name: str, attempt: int) -> bytes:
        """The rows set aside for one missed attempt."""
        path = self.rows_path(name, attempt)
        try:
            return path.read_bytes()
        except OSError as exc:
            raise RunDirectoryError(f"{path}: cannot read the rows of {name}'s attempt {attempt} ({exc})") from None

    def rows_path(self, name: str, attempt: int) -> Path:
        return self.folder / f"{attempt_name(name, attempt) if attempt else name + '.attempt0'}.csv"
