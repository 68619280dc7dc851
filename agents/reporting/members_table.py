"""``report/members.csv`` and ``report/distances_<task>.npz``: the report's numbers, member by member.

One record per member of the grid, task by task, in the order of
:class:`~agents.reporting.behaviour.TaskBehaviour` (methods in grid order, members by index),
which is also the row and column order of the task's distance matrices. A record holds both
forms of every figure:

* ``final_training_return`` (the paper's Table 1 return: :func:`~agents.evaluation.measures.final_training_performance`)
  and ``eval_return`` (deterministic evaluation of the kept checkpoint, from ``summary.json``);
* ``success_project`` (the project's rule) and ``success_official`` (the official scripts');
* ``action_uniqueness_min`` / ``_mean`` (``summary.json``: ``D^rho`` to the other members of
  its population on its own states) and ``state_uniqueness_min`` / ``_mean`` (the MMD in the
  task's PPO-standardised state space, to the same members), and ``gait_uniqueness_min`` / ``_mean``
  (the standardised gait-descriptor distance, :mod:`agents.evaluation.gait_distance`, to the same members);
* early-termination ratios: over all training episodes, the would-be ratio WSR and TNB measure
  (when ``metrics.csv`` logs it), and over the episodes behind the kept checkpoint's score;
* the kept mean action under the member's own constraint, its peers watching
  (:mod:`agents.reporting.own_constraint`: the share of episodes ended and the return), empty
  for members without peers;
* each method's own columns of ``metrics.csv`` at the member's last iteration (:data:`METHOD_FIELDS`:
  Lagrangian IPD's multiplier), empty for other methods;
* the gait descriptors (:mod:`agents.evaluation.gait`).
"""

from __future__ import annotations

import csv
import io
import math
from typing import Any, Mapping, Sequence

import numpy as np

from ..methods import METHODS
from .behaviour import TaskBehaviour
from ..runs.grid_results import GridResults, finite
from ..evaluation.measures import (
    final_training_performance,
    final_value,
    last_iteration,
    official_success,
    success_rate,
    training_early_ratio,
    training_early_ratio_would_be,
)
from .own_constraint import OwnConstraint
from .table1 import WINDOW

__all__ = ["MEMBER_FIELDS", "METHOD_FIELDS", "member_records", "members_csv", "distances_npz"]

#: Every method's own ``metrics.csv`` columns (Lagrangian IPD: ``lagrange_multiplier``), as of the
#: member's last iteration; empty for the members of other methods.
METHOD_FIELDS = tuple(dict.fromkeys(column for method in METHODS.values() for column in method.metrics))

#: The fixed columns of ``members.csv``; the descriptor columns follow them.
MEMBER_FIELDS = (
    "task", "method", "member", "name", "seed",
    "final_training_return", "eval_return",
    "success_project", "success_official", "last_iteration_return", "last_iteration_early_ratio",
    "action_uniqueness_min", "action_uniqueness_mean", "state_uniqueness_min", "state_uniqueness_mean",
    "state_noise_floor", "gait_uniqueness_min", "gait_uniqueness_mean",
    "early_ratio_training", "early_ratio_would_be", "early_ratio_selection",
    "own_constraint_cut_ratio", "own_constraint_return",
    *METHOD_FIELDS,
)


def _number(x: Any) -> float | None:
    return float(x) if finite(x) else None


def _successes(grid: GridResults, task: str) -> dict[str, tuple[list[bool] | None, list[bool] | None]]:
    """Per method: each member's success by the project's rule and by the official one (None: no PPO)."""
    baseline = grid.baseline(task)
    out: dict[str, tuple[list[bool] | None, list[bool] | None]] = {}
    for method, pop in grid.populations[task].items():
        if baseline is None:
            out[method] = (None, None)
            continue
        rows = [pop.member_rows(m["index"]) for m in pop.members]
        ppo = [baseline.member_rows(m["index"]) for m in baseline.members]
        try:
            project = success_rate(rows, ppo, WINDOW)[1]
        except ValueError:  # a PPO member without a finished episode: no bar
            project = None
        try:
            official = official_success(rows, ppo)[1]
        except ValueError:
            official = None
        out[method] = (project, official)
    return out


def member_records(grid: GridResults, behaviours: Sequence[TaskBehaviour],
                   own_constraint: Mapping[tuple[str, str, int], OwnConstraint] | None = None) -> list[dict[str, Any]]:
    """One record per member (see the module's text), task by task in behaviour order.

    :param grid: the grid.
    :param behaviours: :func:`~agents.reporting.behaviour.task_behaviour` of every task.
    :param own_constraint: :func:`~agents.reporting.own_constraint.own_constraint_checks` (``None``: not run).
    """
    own_constraint = own_constraint or {}
    records = []
    for b in behaviours:
        successes = _successes(grid, b.task)
        for row, (method, index) in enumerate(zip(b.methods, b.indices)):
            pop = grid.populations[b.task][method]
            position, member = next((k, m) for k, m in enumerate(pop.members) if int(m["index"]) == index)
            metrics = pop.member_rows(index)
            try:
                final = final_training_performance(metrics)
                last_return, last_early = last_iteration(metrics)
            except ValueError:  # no finished training episode
                final = last_return = last_early = None
            project, official = successes[method]
            state_min, state_mean = b.state_uniqueness(row)
            gait_min, gait_mean = b.gait_uniqueness(row)
            record = {
                "task": b.task, "method": method, "member": index, "name": member["name"],
                "seed": member.get("seed"),
                "final_training_return": final, "eval_return": _number(member.get("eval_return_mean")),
                "success_project": None if project is None else project[position],
                "success_official": None if official is None else official[position],
                "last_iteration_return": last_return, "last_iteration_early_ratio": last_early,
                "action_uniqueness_min": _number(member.get("uniqueness_min")),
                "action_uniqueness_mean": _number(member.get("uniqueness_mean")),
                "state_uniqueness_min": state_min, "state_uniqueness_mean": state_mean,
                "state_noise_floor": b.noise_floors.get(row),
                "gait_uniqueness_min": gait_min, "gait_uniqueness_mean": gait_mean,
                "early_ratio_training": _number(training_early_ratio(metrics)),
                "early_ratio_would_be": _number(training_early_ratio_would_be(metrics)),
                "early_ratio_selection": _number(member.get("early_ratio")),
            }
            check = own_constraint.get((b.task, method, index))
            record["own_constraint_cut_ratio"] = check.cut_ratio if check else None
            record["own_constraint_return"] = check.return_under if check else None
            own = METHODS[method].metrics if method in METHODS else ()
            record.update({column: final_value(metrics, column) if column in own else None for column in METHOD_FIELDS})
            record.update(b.descriptors[row] or {})
            records.append(record)
    return records


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    return repr(value) if isinstance(value, float) else str(value)


def members_csv(records: Sequence[dict[str, Any]]) -> bytes:
    """``members.csv``: :data:`MEMBER_FIELDS`, then every descriptor any record has (empty: not measured).

    Successes are ``1`` / ``0``; floats are written in full precision.
    """
    extra = list(dict.fromkeys(k for r in records for k in r if k not in MEMBER_FIELDS))
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow([*MEMBER_FIELDS, *extra])
    for r in records:
        writer.writerow([_cell(r.get(k)) for k in (*MEMBER_FIELDS, *extra)])
    return out.getvalue().encode()


def distances_npz(behaviour: TaskBehaviour) -> bytes:
    """``distances_<task>.npz``: ``labels``, ``methods``, ``members`` (the order of ``members.csv``),
    ``action`` (pooled ``D^rho``), ``state`` (MMD), ``gait`` (standardised descriptor distance, with
    ``gait_names`` and ``gait_scale``), ``noise_floor`` and the state space (``space_mean``,
    ``space_scale``, ``bandwidth``); a matrix not measured is all NaN.
    """
    n = len(behaviour.labels)
    empty = np.full((n, n), np.nan)
    arrays = {
        "labels": np.asarray(behaviour.labels, dtype=str),
        "methods": np.asarray(behaviour.methods, dtype=str),
        "members": np.asarray(behaviour.indices, dtype=np.int64),
        "action": behaviour.action if behaviour.action is not None else empty,
        "state": behaviour.state if behaviour.state is not None else empty,
        "gait": behaviour.gait.distances if behaviour.gait is not None else empty,
        "gait_names": np.asarray(behaviour.gait.names if behaviour.gait is not None else (), dtype=str),
        "gait_scale": behaviour.gait.scale if behaviour.gait is not None else np.zeros(0),
        "noise_floor": np.float64(np.nan if behaviour.noise_floor is None else behaviour.noise_floor),
        "metric": np.asarray(behaviour.metric),
        "space_source": np.asarray(behaviour.space_source or ""),
    }
    if behaviour.space is not None:
        arrays.update(space_mean=behaviour.space.mean, space_scale=behaviour.space.scale,
                      bandwidth=np.float64(behaviour.space.bandwidth))
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()

