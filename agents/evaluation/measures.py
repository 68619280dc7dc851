"""The paper's population measures, as pure functions of a run's metrics and uniqueness figures.

* **selection window**: the official checkpoint score ``mean_return x (1 - early_ratio)``,
  taken over enough whole finished episodes (at least ``min_steps`` steps and ``min_episodes``
  episodes, the trailing iterations pooled) that one lucky episode cannot pick a checkpoint;
* **success** (paper Section 5.2): a member succeeds if its training return, as a
  ``window``-iteration rolling mean, reaches at any point the plain-PPO population's mean final
  training return on the same task; the **success rate** is the fraction of members that do;
* **final training performance** (the paper's Table 1 return): the episode-weighted mean
  training return of a member's last :data:`FINAL_EPISODES` finished training episodes, taken
  as the trailing whole iterations that together hold at least that many episodes;
* **official success** (the official scripts' rule): a member whose last iteration's training
  return beats the PPO bar (the mean over PPO members of their final training performance)
  with an early-termination ratio in that iteration below :data:`OFFICIAL_EARLY_LIMIT`;
* **relative uniqueness** (paper Fig. 3): a population's mean uniqueness divided by the
  plain-PPO population's mean pairwise uniqueness on the same task (above 1: more diverse
  than independent seeds).

Rows are ``metrics.csv`` rows of one member (dicts with ``episode_return_mean``,
``episode_length_mean``, ``episodes`` and ``early_ratio`` per PPO iteration); empty cells and
NaN mean "no episode finished".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..methods.return_guard import rolling_mean

__all__ = [
    "WindowScore",
    "window_score",
    "selection_scores",
    "rolling_mean",
    "final_training_return",
    "reached",
    "success_rate",
    "relative_uniqueness",
    "training_early_ratio",
    "FINAL_EPISODES",
    "OFFICIAL_EARLY_LIMIT",
    "WOULD_BE_COLUMNS",
    "final_training_performance",
    "last_iteration",
    "official_success",
    "training_early_ratio_would_be",
    "early_column",
    "final_value",
]

#: Finished training episodes behind a member's final training performance (the official scripts' 100).
FINAL_EPISODES = 100
#: The official rule's bound on the early-termination ratio of a successful member.
OFFICIAL_EARLY_LIMIT = 0.1
#: ``metrics.csv`` columns, first found first used, holding the fraction of episodes the constraint
#: *would* have ended for WSR and TNB (which measure it but never end an episode by it).
WOULD_BE_COLUMNS = ("would_be_early_ratio", "early_ratio_would_be", "violation_ratio")


def _number(value: Any) -> float:
    if value is None or value == "":
        return math.nan
    return float(value)


def _count(value: Any) -> int:
    x = _number(value)
    return int(x) if math.isfinite(x) else 0


@dataclass(frozen=True)
class WindowScore:
    """The score of the checkpoint at the end of one iteration, over its trailing window."""

    iteration: int  #: the iteration whose checkpoint is scored
    score: float  #: ``mean_return x (1 - early_ratio)`` over the window
    mean_return: float
    early_ratio: float
    episodes: int  #: finished episodes behind the score
    steps: float  #: environment steps of those episodes
    first_iteration: int  #: the oldest iteration pooled into the window


def window_score(
    rows: Sequence[Mapping[str, Any]], end: int, *, min_steps: int = 2048, min_episodes: int = 10, partial: bool = False
) -> WindowScore | None:
    """The score of the checkpoint after row ``end``, over its trailing window.

    The window pools rows ``end, end-1, ...`` until it holds at least ``min_steps`` steps and
    ``min_episodes`` episodes. A window that cannot be filled gives ``None``, or with
    ``partial`` the score over everything up to ``end`` (``None`` only with no episode at all).
    """
    if min_steps < 0 or min_episodes < 1:
        raise ValueError(f"min_steps must be >= 0 and min_episodes >= 1, got {min_steps}, {min_episodes}")
    episodes, steps, ret_sum, early_sum = 0, 0.0, 0.0, 0.0
    for j in range(end, -1, -1):
        n = _count(rows[j]["episodes"])
        if n:
            episodes += n
            steps += n * _number(rows[j]["episode_length_mean"])
            ret_sum += n * _number(rows[j]["episode_return_mean"])
            early_sum += n * _number(rows[j]["early_ratio"])
        if episodes >= min_episodes and steps >= min_steps:
            break
    else:
        if not (partial and episodes):
            return None
        j = 0
    mean_return, early_ratio = ret_sum / episodes, early_sum / episodes
    return WindowScore(
        iteration=int(_number(rows[end]["iteration"])),
        score=mean_return * (1.0 - early_ratio),
        mean_return=mean_return,
        early_ratio=early_ratio,
        episodes=episodes,
        steps=steps,
        first_iteration=int(_number(rows[j]["iteration"])),
    )


def selection_scores(
    rows: Sequence[Mapping[str, Any]], *, min_steps: int = 2048, min_episodes: int = 10
) -> list[WindowScore]:
    """Score every iteration's checkpoint over the episodes finished in it and just before it.

    The window of iteration ``i`` pools iterations ``i, i-1, ...`` until it holds at least
    ``min_steps`` steps and ``min_episodes`` episodes; iterations whose window cannot be
    filled (early in training) get no score. A longer window favours policies that are good
    for a while over a lucky batch; the pooled episodes come from the last few policies, the
    price of scoring with training episodes only.
    """
    scores = [window_score(rows, i, min_steps=min_steps, min_episodes=min_episodes) for i in range(len(rows))]
    return [s for s in scores if s is not None]


def _returns(rows: Sequence[Mapping[str, Any]]) -> list[float]:
    return [_number(r["episode_return_mean"]) for r in rows]


def final_training_return(rows: Sequence[Mapping[str, Any]], window: int = 5) -> float:
    """A member's final training return: the rolling mean at its last iteration."""
    curve = rolling_mean(_returns(rows), window)
    if not len(curve) or not math.isfinite(curve[-1]):
        raise ValueError("the member finished no training episode")
    return float(curve[-1])


def reached(rows: Sequence[Mapping[str, Any]], bar: float, window: int = 5) -> bool:
    """Whether the member's rolling training return reaches ``bar`` at any iteration."""
    curve = rolling_mean(_returns(rows), window)
    return bool(np.any(curve[np.isfinite(curve)] >= bar))


def success_rate(
    members: Iterable[Sequence[Mapping[str, Any]]], ppo_members: Iterable[Sequence[Mapping[str, Any]]], window: int = 5
) -> tuple[float, list[bool], float]:
    """``(rate, per-member success, bar)``: the bar is the PPO population's mean final training return.

    :param members: each member's metrics rows.
    :param ppo_members: each member's rows of the same task's plain-PPO population.
    """
    ppo = [final_training_return(rows, window) for rows in ppo_members]
    if not ppo:
        raise ValueError("the plain-PPO baseline population has no members")
    bar = float(np.mean(ppo))
    flags = [reached(rows, bar, window) for rows in members]
    if not flags:
        raise ValueError("the population has no members")
    return sum(flags) / len(flags), flags, bar


def relative_uniqueness(population_uniqueness: float, ppo_pairwise_uniqueness: float) -> float:
    """``population_uniqueness / ppo_pairwise_uniqueness`` (paper Fig. 3)."""
    if not (math.isfinite(ppo_pairwise_uniqueness) and ppo_pairwise_uniqueness > 0):
        raise ValueError(f"the plain-PPO population's pairwise uniqueness must be > 0, got {ppo_pairwise_uniqueness}")
    return float(population_uniqueness) / float(ppo_pairwise_uniqueness)


def training_early_ratio(rows: Sequence[Mapping[str, Any]]) -> float:
    """Fraction of all the member's training episodes that the constraint ended (NaN if none finished)."""
    episodes = early = 0.0
    for r in rows:
        n = _number(r["episodes"])
        if math.isfinite(n) and n > 0:
            episodes += n
            early += n * _number(r["early_ratio"])
    return early / episodes if episodes else math.nan


def early_column(rows: Sequence[Mapping[str, Any]]) -> str:
    """The would-be early ratio column (:data:`WOULD_BE_COLUMNS`) when the log has one with a value,
    else ``early_ratio``.

    :param rows: one member's ``metrics.csv`` rows.
    """
    for name in WOULD_BE_COLUMNS:
        if rows and name in rows[0] and any(math.isfinite(_number(r.get(name))) for r in rows):
            return name
    return "early_ratio"


def final_training_performance(rows: Sequence[Mapping[str, Any]], episodes: int = FINAL_EPISODES) -> float:
    """The member's final training performance: episode-weighted mean return of its last ``episodes``
    finished training episodes (the trailing whole iterations that hold at least that many; all of
    them when the member finished fewer).

    :param rows: the member's ``metrics.csv`` rows in iteration order.
    :param episodes: how many finished episodes to take.
    :raises ValueError: the member finished no training episode.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    count, total = 0, 0.0
    for r in reversed(rows):
        n = _count(r["episodes"])
        if n:
            count += n
            total += n * _number(r["episode_return_mean"])
        if count >= episodes:
            break
    if not count:
        raise ValueError("the member finished no training episode")
    return total / count


def last_iteration(rows: Sequence[Mapping[str, Any]]) -> tuple[float, float]:
    """``(return, early ratio)`` of the member's last iteration that finished an episode.

    The early ratio is the would-be ratio (:data:`WOULD_BE_COLUMNS`) where the log has one,
    so WSR and TNB are judged by the violations they measured rather than by a ratio of 0.

    :raises ValueError: the member finished no training episode.
    """
    column = early_column(rows)
    for r in reversed(rows):
        if _count(r["episodes"]):
            early = _number(r.get(column))
            return _number(r["episode_return_mean"]), early if math.isfinite(early) else 0.0
    raise ValueError("the member finished no training episode")


def official_success(
    members: Iterable[Sequence[Mapping[str, Any]]], ppo_members: Iterable[Sequence[Mapping[str, Any]]]
) -> tuple[float, list[bool], float]:
    """``(rate, per-member success, bar)`` by the official rule: a member succeeds when its last
    iteration's training return beats the bar and that iteration's early ratio is below
    :data:`OFFICIAL_EARLY_LIMIT`; the bar is the mean over PPO members of
    :func:`final_training_performance`.

    :param members: each member's metrics rows.
    :param ppo_members: each member's rows of the same task's plain-PPO population.
    """
    ppo = [final_training_performance(rows) for rows in ppo_members]
    if not ppo:
        raise ValueError("the plain-PPO baseline population has no members")
    bar = float(np.mean(ppo))
    flags = []
    for rows in members:
        ret, early = last_iteration(rows)
        flags.append(bool(ret > bar and early < OFFICIAL_EARLY_LIMIT))
    if not flags:
        raise ValueError("the population has no members")
    return sum(flags) / len(flags), flags, bar


def training_early_ratio_would_be(rows: Sequence[Mapping[str, Any]]) -> float | None:
    """Like :func:`training_early_ratio` on the would-be column; ``None`` when the log has none."""
    column = early_column(rows)
    if column == "early_ratio":
        return None
    kept = [{**r, "early_ratio": r[column]} for r in rows if math.isfinite(_number(r.get(column)))]
    return training_early_ratio(kept)


def final_value(rows: Sequence[Mapping[str, Any]], column: str) -> float | None:
    """The column's value at the member's last iteration that logged one (a method's own column,
    e.g. Lagrangian IPD's ``lagrange_multiplier``); ``None`` where no row has it.

    :param rows: the member's ``metrics.csv`` rows, in order.
    :param column: the column.
    """
    for row in reversed(rows):
        value = row.get(column)
        if value not in (None, ""):
            number = _number(value)
            return number if math.isfinite(number) else None
    return None
