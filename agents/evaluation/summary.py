"""A run's summary: each member's evaluation return, uniqueness (by action and by state) and gait,
and a plain-text table of it."""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import numpy as np

from ipd_zoo.store.population import Member, Population
from ipd_zoo.versions import installed_versions

from .rollouts import evaluate_policy, evaluation_seed, mean_pairwise_uniqueness, population_uniqueness
from .state_distance import StateSpace, nearest_and_mean, state_distance_matrix

__all__ = ["summarise", "summary_table", "SUMMARY_GAIT_EPISODES"]

#: Episodes behind each member's gait descriptors in ``summary.json``.
SUMMARY_GAIT_EPISODES = 3


def summarise(
    store: Population,
    *,
    env: str,
    method: str,
    threshold: float,
    config: Mapping[str, Any],
    visited_states: Callable[[Member], np.ndarray | None],
    eval_episodes: int,
    default_seed: Callable[[int], int],
    gait_episodes: int = SUMMARY_GAIT_EPISODES,
    metric: str = "l2",
) -> dict[str, Any]:
    """The figures written to ``summary.json``.

    Besides the action uniqueness, each member gets its state uniqueness (``state_uniqueness_min``,
    Definition 2's form, and ``state_uniqueness_mean``: the RBF-MMD to the other members'
    evaluation states, in the state space standardised by this population; a grid's report
    measures it again in the space of the task's PPO population) and its gait ``descriptors``
    (:mod:`agents.evaluation.gait`; ``None`` for a task without a foot table).

    :param store: the run's population.
    :param env: the task.
    :param method: the method's name.
    :param threshold: the run's r0.
    :param config: the run's settings, copied into the summary.
    :param visited_states: a member's saved evaluation states, or ``None`` to evaluate it again.
    :param eval_episodes: episodes of such a new evaluation.
    :param default_seed: the training seed of member ``index`` when its metadata lacks one.
    :param gait_episodes: deterministic episodes behind each member's gait descriptors (0: none).
    :param metric: the action distance of the uniqueness figures (the run's ``--metric``).
    """
    members = store.members()
    states = []
    for m in members:
        saved = visited_states(m)
        if saved is None:  # evaluated elsewhere (e.g. a store copied in): measure again
            seed = evaluation_seed(m.metadata.get("seed", default_seed(m.index)))
            saved = evaluate_policy(m.policy, env, eval_episodes, seed=seed).states
        states.append(saved)
    matrix = population_uniqueness([m.policy for m in members], states, metric) if members else np.zeros((0, 0))
    state = state_distance_matrix(states, StateSpace.fit(states)) if len(members) > 1 else None
    rows = [_member_row(m, i, matrix) for i, m in enumerate(members)]
    for i, (row, m) in enumerate(zip(rows, members)):
        low, mean = nearest_and_mean(state, i, range(len(members))) if state is not None else (None, None)
        row["state_uniqueness_min"], row["state_uniqueness_mean"] = low, mean
        row["descriptors"] = _descriptors(m, env, gait_episodes, default_seed)
    returns = np.array([r["eval_return_mean"] for r in rows], dtype=float)
    return {
        "env": env,
        "method": method,
        "threshold": threshold,
        "members": rows,
        "population": {
            "return_mean": _finite_or_none(float(returns.mean())) if len(rows) else None,
            "return_std": _finite_or_none(float(returns.std())) if len(rows) else None,
            "uniqueness_mean": _finite_or_none(mean_pairwise_uniqueness(matrix)),
        },
        "uniqueness_matrix": matrix.tolist(),
        "state_distance_matrix": state.tolist() if state is not None else None,
        "state_space": "this population" if state is not None else None,
        "config": dict(config),
        # what computed these figures: a seed repeats a run only on the same physics and numerics
        "versions": installed_versions(),
    }


def _member_row(member: Member, i: int, matrix: np.ndarray) -> dict[str, Any]:
    """One member's figures; uniqueness is row ``i`` of the matrix (on the member's own states).

    ``uniqueness_to_peers`` is the paper's Definition 2 for the member: ``D^rho`` to the nearest
    of the peers it trained against (seeded peers included), on its own states. ``early_ratio``
    is over the episodes behind the chosen checkpoint's score (``selection_episodes``),
    ``early_ratio_training`` over all its training episodes.
    """
    others = [j for j in range(len(matrix)) if j != i]
    earlier = list(range(i))
    md = member.metadata
    return {
        "index": member.index,
        "name": member.name,
        "eval_return_mean": md.get("final_return"),
        "eval_return_std": md.get("eval_return_std"),
        "uniqueness_min": float(matrix[i, others].min()) if others else None,
        "uniqueness_mean": float(matrix[i, others].mean()) if others else None,
        "uniqueness_nearest_earlier": float(matrix[i, earlier].min()) if earlier else None,
        "uniqueness_to_peers": md.get("uniqueness_to_peers"),
        "num_peers": md.get("num_peers"),
        "early_ratio": md.get("early_ratio"),
        "early_ratio_training": md.get("early_ratio_training"),
        "selection_episodes": md.get("selection_episodes"),
        "selection_score": md.get("selection_score"),
        "selection_eval_return": md.get("selection_eval_return"),  # --select eval: what it was picked on
        "selection_eval_early_ratio": md.get("selection_eval_early_ratio"),  # --select-under-constraint
        "eval_return_by_select": md.get("eval_return_by_select"),  # --compare-selections
        "selected": md.get("selected"),
        "promoted": member.promoted,  # in the peer set of later learners (see --peers-min-return)
        "steps": md.get("steps"),
        "wall_time_s": md.get("wall_time_s"),
        "selection_time_s": md.get("selection_time_s"),  # the checkpoint rule's own time (--select eval)
        "selected_iteration": md.get("selected_iteration"),
        "seed": md.get("seed"),
        # --retry-below only: which training of the member was kept, and what the others cost
        **({"attempt": md["attempt"],
            "missed_attempt_returns": [m["eval_return"] for m in md.get("missed_attempts", [])],
            "missed_attempt_wall_time_s": sum(m.get("wall_time_s", 0.0) for m in md.get("missed_attempts", []))}
           if "attempt" in md else {}),
    }


def _descriptors(member: Member, env: str, episodes: int, default_seed: Callable[[int], int]) -> dict[str, Any] | None:
    """The member's gait descriptors over ``episodes`` evaluation-seeded episodes (None: no foot table)."""
    from .gait import descriptor_names, gait_descriptors

    try:
        descriptor_names(env)
    except ValueError:  # not a MuJoCo walker: no feet to read
        return None
    if episodes < 1:
        return None
    seed = evaluation_seed(member.metadata.get("seed", default_seed(member.index)))
    return {k: _finite_or_none(v) for k, v in gait_descriptors(member.policy, env, episodes, seed=seed).items()}


def _finite_or_none(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def summary_table(summary: Mapping[str, Any]) -> str:
    """A plain-text table of the members: return, uniqueness to their peers, early ratios (training, chosen).

    :param summary: from :func:`summarise` (or ``summary.json``).
    """

    def fmt(x: Any, spec: str) -> str:
        return "-" if x is None else format(x, spec)

    lines = [
        f"{summary['method'].upper()} population on {summary['env']} (threshold r0 = {summary['threshold']:.3g})",
        f"{'member':>8} {'return':>16} {'U to its peers':>15} {'U min (all)':>12} {'state U min':>12}"
        f" {'early (train)':>14} {'early (chosen)':>15}",
    ]
    for r in summary["members"]:
        ret = f"{fmt(r['eval_return_mean'], '.1f')} ± {fmt(r['eval_return_std'], '.1f')}"
        to_peers = r.get("uniqueness_to_peers", r.get("uniqueness_nearest_earlier"))
        lines.append(
            f"{r['index']:>8} {ret:>16} {fmt(to_peers, '.3f'):>15} "
            f"{fmt(r['uniqueness_min'], '.3f'):>12} {fmt(r.get('state_uniqueness_min'), '.3f'):>12}"
            f" {fmt(r.get('early_ratio_training'), '.3f'):>14}"
            f" {fmt(r['early_ratio'], '.3f'):>15}"
        )
    pop = summary["population"]
    lines.append(
        f"population: return {fmt(pop['return_mean'], '.1f')} ± {fmt(pop['return_std'], '.1f')} "
        "(mean ± std over members, ddof 0), "
        f"mean pairwise uniqueness {fmt(pop['uniqueness_mean'], '.3f')}"
    )
    return "\n".join(lines)
