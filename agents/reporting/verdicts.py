"""Every population figure with its interval, every method-vs-PPO comparison with its test, and
the per-task verdicts decided on intervals (never on point estimates).

From the member records (:func:`agents.reporting.members_table.member_records`):

* a population's figure is the mean over its members with a percentile-bootstrap 95 %
  interval over members (:func:`~agents.reporting.intervals.bootstrap_interval`);
* a return is compared with PPO's as the difference of the means, a uniqueness as the ratio of
  the means (relative uniqueness), each with a bootstrap interval (both samples resampled) and
  an exact permutation test of the members' values;
* the verdict is where that interval lies: ``above`` / ``below`` the reference (0 for a
  difference, 1 for a ratio) when the whole interval is on one side, else ``indistinguishable``;
  with fewer than :data:`MIN_VERDICT_MEMBERS` members on either side there is no verdict (two
  members' state uniqueness are one distance twice: their interval has no width and says nothing).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from typing import Any, Sequence

from ..runs.grid_results import BASELINE, finite
from .intervals import (
    Interval,
    bootstrap_difference_interval,
    bootstrap_interval,
    bootstrap_ratio_interval,
    permutation_test,
    verdict,
)

__all__ = ["MIN_VERDICT_MEMBERS", "QUANTITIES", "descriptor_table", "Quantity", "Comparison", "comparisons", "comparisons_csv", "interval_table",
           "verdict_paragraphs"]


#: Members each population needs before a comparison gets a verdict.
MIN_VERDICT_MEMBERS = 3


@dataclass(frozen=True)
class Quantity:
    """A member figure the report compares: its ``members.csv`` column and how it is compared."""

    key: str
    label: str
    kind: str  #: ``"difference"`` (vs PPO's mean), ``"ratio"`` (over PPO's mean) or ``"rate"`` (no comparison)


QUANTITIES = (
    Quantity("final_training_return", "return, final training (paper)", "difference"),
    Quantity("eval_return", "return, evaluation of the kept checkpoint", "difference"),
    Quantity("action_uniqueness_min", "relative uniqueness, action, min (Definition 2)", "ratio"),
    Quantity("action_uniqueness_mean", "relative uniqueness, action, mean", "ratio"),
    Quantity("state_uniqueness_min", "relative uniqueness, state, min (Definition 2)", "ratio"),
    Quantity("state_uniqueness_mean", "relative uniqueness, state, mean", "ratio"),
    Quantity("gait_uniqueness_min", "relative uniqueness, gait, min (Definition 2)", "ratio"),
    Quantity("gait_uniqueness_mean", "relative uniqueness, gait, mean", "ratio"),
    Quantity("success_project", "success rate, project's rule", "rate"),
    Quantity("success_official", "success rate, official rule", "rate"),
)


@dataclass(frozen=True)
class Comparison:
    """One population's figure and, for a method other than PPO, how it compares with PPO's."""

    task: str
    method: str
    quantity: Quantity
    value: Interval  #: mean over members, bootstrap 95 % interval
    against: Interval | None = None  #: difference or ratio to PPO (None: PPO itself, a rate, no PPO)
    p: float | None = None  #: permutation test of the members' values against PPO's
    verdict: str | None = None

    def row(self) -> dict[str, Any]:
        """A ``comparisons.csv`` row."""
        out = {"task": self.task, "method": self.method, "quantity": self.quantity.key,
               "kind": self.quantity.kind, "n": self.value.n, "estimate": self.value.estimate,
               "low": self.value.low, "high": self.value.high}
        against = self.against
        out.update(vs_ppo=against.estimate if against else None, vs_ppo_low=against.low if against else None,
                   vs_ppo_high=against.high if against else None, p=self.p, verdict=self.verdict)
        return out


def _values(records: Sequence[dict[str, Any]], task: str, method: str, key: str) -> list[float]:
    return [float(r[key]) for r in records if r["task"] == task and r["method"] == method
            and (isinstance(r.get(key), bool) or finite(r.get(key)))]


def comparisons(records: Sequence[dict[str, Any]], *, seed: int = 0) -> list[Comparison]:
    """Every population figure of :data:`QUANTITIES` that has values, with its comparison to PPO.

    :param records: the member records.
    :param seed: seed of the bootstraps (the report is deterministic).
    """
    out = []
    pairs = dict.fromkeys((r["task"], r["method"]) for r in records)
    for task, method in pairs:
        for q in QUANTITIES:
            mine = _values(records, task, method, q.key)
            if not mine:
                continue
            value = bootstrap_interval(mine, seed=seed)
            ppo = _values(records, task, BASELINE, q.key)
            if method == BASELINE or q.kind == "rate" or not ppo:
                out.append(Comparison(task, method, q, value))
                continue
            if q.kind == "ratio":
                if not sum(ppo):
                    out.append(Comparison(task, method, q, value))
                    continue
                against, reference = bootstrap_ratio_interval(mine, ppo, seed=seed), 1.0
            else:
                against, reference = bootstrap_difference_interval(mine, ppo, seed=seed), 0.0
            judged = min(len(mine), len(ppo)) >= MIN_VERDICT_MEMBERS
            out.append(Comparison(task, method, q, value, against, permutation_test(mine, ppo, seed=seed),
                                  verdict(against, reference) if judged else None))
    return out


def comparisons_csv(found: Sequence[Comparison]) -> bytes:
    """``comparisons.csv``: one row per population and quantity (empty cells: not compared)."""
    fields = ("task", "method", "quantity", "kind", "n", "estimate", "low", "high", "vs_ppo", "vs_ppo_low",
              "vs_ppo_high", "p", "verdict")
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(fields)
    for c in found:
        row = c.row()
        writer.writerow(["" if row[f] is None else repr(row[f]) if isinstance(row[f], float) else row[f]
                         for f in fields])
    return out.getvalue().encode()


def format_interval(i: Interval, spec: str) -> str:
    """``estimate [low, high]``, each number formatted by ``spec``."""
    return f"{format(i.estimate, spec)} [{format(i.low, spec)}, {format(i.high, spec)}]"


def _spec(q: Quantity) -> str:
    return ".0f" if q.kind == "difference" else ".2f"


def interval_table(found: Sequence[Comparison]) -> list[str]:
    """Markdown: a row per population, a column per quantity, ``mean [95 % interval]`` over members;
    a uniqueness column is the relative form (over PPO's mean), PPO's own row its raw mean."""
    quantities = [q for q in QUANTITIES if any(c.quantity == q for c in found)]
    head = ["Task", "Method", "n"] + [q.label for q in quantities]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for task, method in dict.fromkeys((c.task, c.method) for c in found):
        mine = {c.quantity.key: c for c in found if c.task == task and c.method == method}
        n = max(c.value.n for c in mine.values())
        cells = [task, method.upper(), str(n)]
        for q in quantities:
            c = mine.get(q.key)
            if c is None:
                cells.append("—")
            elif q.kind == "ratio" and c.against is not None:
                cells.append(format_interval(c.against, ".2f"))
            elif q.kind == "ratio" and method == BASELINE:
                cells.append(f"1 (raw {format_interval(c.value, '.3g')})")
            else:
                cells.append(format_interval(c.value, _spec(q)))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def verdict_paragraphs(found: Sequence[Comparison], noise: dict[str, str] | None = None) -> list[str]:
    """One paragraph per task: each method against PPO, quantity by quantity, ``above`` /
    ``indistinguishable`` / ``below`` with the interval and the permutation p.

    :param found: from :func:`comparisons`.
    :param noise: ``{task: sentence}`` about the state distance's noise floor, appended.
    """
    paragraphs = []
    for task in dict.fromkeys(c.task for c in found):
        methods = [m for m in dict.fromkeys(c.method for c in found if c.task == task) if m != BASELINE]
        if BASELINE not in {c.method for c in found if c.task == task}:
            text = f"**{task}**: no {BASELINE.upper()} population, so no method is compared with PPO."
        elif not methods:
            text = f"**{task}**: only the {BASELINE.upper()} population; nothing to compare."
        else:
            parts = []
            for method in methods:
                said = []
                for c in found:
                    if c.task != task or c.method != method or c.against is None:
                        continue
                    what = "difference" if c.quantity.kind == "difference" else "ratio"
                    word = (f"**{c.verdict}**" if c.verdict else
                            f"not judged (fewer than {MIN_VERDICT_MEMBERS} members a population)")
                    said.append(f"{c.quantity.label}: {word} ({what} {format_interval(c.against, _spec(c.quantity))}, "
                                f"p = {c.p:.2f})")
                parts.append(f"{method.upper()} against PPO — " + ("; ".join(said) if said else "nothing to compare")
                             + ".")
            text = f"**{task}**: " + " ".join(parts)
        if noise and task in noise:
            text += " " + noise[task]
        paragraphs.append(text)
    return paragraphs


def descriptor_table(records: Sequence[dict[str, Any]], names: Sequence[str], *, seed: int = 0) -> list[str]:
    """Markdown: per population, each gait descriptor's mean over members with its bootstrap 95 % interval.

    :param records: the member records.
    :param names: the descriptor keys to show, in order.
    :param seed: seed of the bootstraps.
    """
    head = ["Task", "Method", "n", *[n.replace("_", " ") for n in names]]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for task, method in dict.fromkeys((r["task"], r["method"]) for r in records):
        cells, count = [], 0
        for name in names:
            values = _values(records, task, method, name)
            count = max(count, len(values))
            cells.append(format_interval(bootstrap_interval(values, seed=seed), ".3g") if values else "—")
        if count:
            lines.append("| " + " | ".join([task, method.upper(), str(count), *cells]) + " |")
    return lines if len(lines) > 2 else []
