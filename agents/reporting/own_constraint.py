"""Does each kept policy obey the constraint it trained under?

Training enforces a member's constraint on its *sampled* actions, and the member is then kept
and judged by its *mean* action. The two can part: a learner whose sampled actions are noisy
enough to fall before the cumulative rule's budget runs out is never cut in training, while its
mean action hops like its peers and would be cut at the same point every episode. Such a member
is not unique by the rule it was trained to satisfy, whatever its return.

This replays each member's mean action with the peers it trained against watching, under its
own recorded constraint (enforced, whatever the method: for the methods that only measure it, the
share of episodes it *would* end), on the member's evaluation seeds. Members without peers
(plain PPO, a first member without seeded peers) have nothing to obey.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ipd_zoo import ConstraintSpec

from ..evaluation.rollouts import evaluate_under_constraint, evaluation_seed
from ..methods import METHODS
from ..runs.grid_results import GridResults, GridResultsError
from ..runs.member_record import PeerRecordError, recorded_constraint, recorded_peers
from ..runs.run_dir import RunDirectory
from .intervals import bootstrap_interval
from .verdicts import format_interval

__all__ = ["CONSTRAINT_EPISODES", "OwnConstraint", "check_store", "own_constraint_checks", "own_constraint_table"]

#: Episodes per member (each on a seed of the member's evaluation).
CONSTRAINT_EPISODES = 5


@dataclass(frozen=True)
class OwnConstraint:
    """One member's mean action, played under its own constraint."""

    cut_ratio: float  #: share of the episodes the constraint ended
    return_under: float  #: mean return, an episode's counted up to where the constraint ended it
    peers: int  #: peers it was judged against


def check_store(store: Any, episodes: int = CONSTRAINT_EPISODES, *, threshold: float | None = None,
                log=None) -> dict[int, OwnConstraint]:
    """``{member index: check}`` for every member of ``store`` that has peers.

    :param store: a population store (:class:`ipd_zoo.Population`) of a method with peers.
    :param episodes: deterministic episodes per member, on the member's evaluation seeds.
    :param threshold: ``r0`` for members that record none (``None``: such members are skipped).
    :param log: called with a line per member (``None``: silent).
    :raises GridResultsError: a member's peer record names a peer that cannot be found.
    """
    members = sorted(store.members(), key=lambda m: m.index)
    out: dict[int, OwnConstraint] = {}
    for k, member in enumerate(members):
        try:
            peers = recorded_peers(member, store)
        except PeerRecordError as exc:
            raise GridResultsError(str(exc)) from None
        if peers is None:  # frozen before the record: the earlier members of its store
            peers = [m.policy for m in members[:k]]
        r0 = member.metadata.get("threshold", threshold)
        if not peers or r0 is None:
            continue
        spec = ConstraintSpec(threshold=float(r0), **recorded_constraint(member))
        seed = evaluation_seed(member.metadata.get("seed", member.index))
        returns, cut = evaluate_under_constraint(member.policy, store.task, peers, spec, episodes, seed=seed)
        out[member.index] = OwnConstraint(float(cut.mean()), float(returns.mean()), len(peers))
        if log is not None:
            log(f"{member.name} under its own constraint ({len(peers)} peers): {cut.mean():.0%} of {episodes} "
                f"episodes ended, return {returns.mean():.0f}")
    return out


def own_constraint_checks(grid: GridResults, episodes: int = CONSTRAINT_EPISODES,
                          log=print) -> dict[tuple[str, str, int], OwnConstraint]:
    """``{(task, method, member index): check}`` for every member of a method with peers that has
    some (stores copied without their policies are skipped, as are all members when ``episodes`` is 0).

    :param grid: the grid.
    :param episodes: deterministic episodes per member.
    :raises GridResultsError: a member's peer record names a peer that cannot be found.
    """
    out: dict[tuple[str, str, int], OwnConstraint] = {}
    if episodes < 1:
        return out
    for pop in grid.all():
        if not METHODS[pop.method].has_peers or not RunDirectory(pop.path).store.exists():
            continue
        checks = check_store(pop.store(), episodes, threshold=pop.summary.get("threshold"),
                             log=lambda line, pop=pop: log(f"{pop.label} {line}"))
        out.update({(pop.task, pop.method, index): check for index, check in checks.items()})
    return out


def own_constraint_table(records: Sequence[dict[str, Any]], *, seed: int = 0) -> list[str]:
    """Markdown rows: per task and method, the members checked, the share of their episodes the
    constraint ended and the return under it (means over members with bootstrap 95 % intervals),
    beside the plain evaluation return, and how many members it never ended. Empty without checks."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        if r.get("own_constraint_cut_ratio") is not None:
            groups.setdefault((r["task"], r["method"]), []).append(r)
    if not groups:
        return []

    def cell(values: list[float], spec: str) -> str:  # one member: its figure, no interval
        return format(values[0], spec) if len(values) < 2 else format_interval(bootstrap_interval(values, seed=seed), spec)

    lines = ["| Task | Method | members with peers | episodes ended by its constraint | return under it | "
             "return, plain evaluation | members never ended |", "|---|---|---|---|---|---|---|"]
    for (task, method), rows in groups.items():
        cut = [float(r["own_constraint_cut_ratio"]) for r in rows]
        under = [float(r["own_constraint_return"]) for r in rows]
        plain = [float(r["eval_return"]) for r in rows if r.get("eval_return") is not None]
        never = sum(1 for c in cut if c == 0.0)
        lines.append(f"| {task} | {method.upper()} | {len(rows)} | {cell(cut, '.2f')} | {cell(under, '.0f')} | "
                     f"{cell(plain, '.0f') if plain else ''} | {never} of {len(rows)} |")
    return lines
