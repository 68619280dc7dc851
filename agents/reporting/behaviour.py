"""The behaviour of every member of one task of a grid: pooled distances, state uniqueness, gaits.

For a task of a grid (:mod:`agents.runs.grid_results`) :func:`task_behaviour` puts every
member of every method in one order (methods in grid order, members by index: the order of
``report/members.csv``) and measures, as far as the run files allow:

* the **pooled action distance** ``D^rho`` between every two members, on the union of their
  evaluation states (needs the population stores);
* the **state distance** (RBF-MMD, :mod:`agents.evaluation.state_distance`) between every two
  members' evaluation state samples, in a space standardised by the task's PPO population (by
  all members when the task has none, and the result says so);
* each member's **state uniqueness**, ``min`` (Definition 2's form) and ``mean`` over the other
  members of its own population, as the action uniqueness of ``summary.json`` is taken;
* the **noise floor** of the state distance: the PPO members (every member without PPO)
  evaluated again under other seeds, the MMD to their saved sample;
* each member's **gait descriptors** (:mod:`agents.evaluation.gait`), from ``summary.json``
  when training wrote them, else from the simulator, and the **gait distance** between every two
  members (:mod:`agents.evaluation.gait_distance`), with each member's gait uniqueness taken as
  the state uniqueness is.

Anything that cannot be measured (a store that was not kept, a task without a foot table) is
``None`` with a note saying why; nothing here fails a report for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from ipd_zoo.core.distances import uniqueness_matrix
from ipd_zoo.core.metrics import metric_names

from ..evaluation.rollouts import evaluate_policy, evaluation_seed
from ..runs.grid_results import BASELINE, GridResults, PopulationRuns
from ..runs.run_dir import RunDirectory
from ..evaluation.gait_distance import GaitDistances, gait_distance_matrix
from ..evaluation.state_distance import StateSpace, mmd, nearest_and_mean, state_distance_matrix

__all__ = [
    "MAX_POOLED_STATES",
    "NOISE_SEED_OFFSET",
    "GAIT_EPISODES",
    "TaskBehaviour",
    "pooled_uniqueness",
    "task_behaviour",
]

#: At most this many pooled states for a task's action matrix, an equal share from every member.
MAX_POOLED_STATES = 6000
#: The noise floor's re-evaluation is seeded this far from the member's own evaluation seed.
NOISE_SEED_OFFSET = 1_000_000
#: Episodes behind a member's gait descriptors when the report computes them.
GAIT_EPISODES = 3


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


@dataclass
class TaskBehaviour:
    """What :func:`task_behaviour` measured on one task; lists are in member order."""

    task: str
    methods: list[str]  #: each member's method
    indices: list[int]  #: each member's index in its population
    labels: list[str]  #: ``"<method> m<index>"``
    groups: list[tuple[str, int]]  #: ``(method, members)`` in order
    metric: str  #: the action distance of the action matrix
    action: np.ndarray | None = None  #: ``(N, N)`` pooled ``D^rho`` (None: no stores)
    state: np.ndarray | None = None  #: ``(N, N)`` state MMD (None: no evaluation states)
    space: StateSpace | None = None
    space_source: str | None = None  #: ``"ppo"`` or ``"all members"``
    noise_floors: dict[int, float] = field(default_factory=dict)  #: member row -> MMD to its own re-evaluation
    descriptors: list[dict[str, float] | None] = field(default_factory=list)
    gait: GaitDistances | None = None  #: descriptor distances (None: some member has no descriptors)
    notes: list[str] = field(default_factory=list)

    @property
    def noise_floor(self) -> float | None:
        """The mean of the measured floors (``None`` when none was measured)."""
        return float(np.mean(list(self.noise_floors.values()))) if self.noise_floors else None

    def rows_of(self, method: str) -> list[int]:
        """The member rows of one method."""
        return [i for i, m in enumerate(self.methods) if m == method]

    def state_uniqueness(self, row: int) -> tuple[float | None, float | None]:
        """``(min, mean)`` state distance of the member to the others of its own population."""
        if self.state is None:
            return None, None
        low, mean = nearest_and_mean(self.state, row, self.rows_of(self.methods[row]))
        return (None, None) if not np.isfinite(low) else (low, mean)

    def gait_uniqueness(self, row: int) -> tuple[float | None, float | None]:
        """``(min, mean)`` gait distance of the member to the others of its own population."""
        if self.gait is None:
            return None, None
        low, mean = nearest_and_mean(self.gait.distances, row, self.rows_of(self.methods[row]))
        return (None, None) if not np.isfinite(low) else (low, mean)


def _task_metric(pops: Sequence[PopulationRuns]) -> str:
    metrics = {pop.setting("metric", "l2") for pop in pops} - {None}
    metric = metrics.pop() if len(metrics) == 1 else "l2"
    # the action matrix compares actions: runs under the state metric are compared by l2 there
    return metric if metric in metric_names("action") else "l2"


def _policies(pop: PopulationRuns, missing: list[str]) -> list[Any] | None:
    if not RunDirectory(pop.path).store.exists():  # a grid copied without its stores (e.g. benchmarks/data)
        missing.append(pop.method)
        return None
    return [m.policy for m in pop.store_members()]  # a store that is there but broken is an error


def _states(pop: PopulationRuns, member: dict[str, Any], policy: Any | None) -> np.ndarray | None:
    if RunDirectory(pop.path).evaluation(member["name"]).is_file():
        return pop.states(member["name"])
    if policy is None:
        return None
    # A store brought in without its evaluation: evaluate it again, as the summary does.
    seed = evaluation_seed(member.get("seed", member["index"]))
    return evaluate_policy(policy, pop.task, int(pop.setting("eval_episodes", 10)), seed=seed).states


def _descriptors(pop: PopulationRuns, member: dict[str, Any], policy: Any | None,
                 episodes: int) -> dict[str, float] | None:
    recorded = member.get("descriptors")
    if isinstance(recorded, dict) and recorded:
        return {k: float(v) if v is not None else float("nan") for k, v in recorded.items()}
    if policy is None or episodes < 1:
        return None
    from ..evaluation.gait import gait_descriptors

    seed = evaluation_seed(member.get("seed", member["index"]))
    return gait_descriptors(policy, pop.task, episodes, seed=seed)


def task_behaviour(
    grid: GridResults, task: str, *, gait_episodes: int = GAIT_EPISODES, noise_floor: bool = True,
    log: Callable[[str], None] = lambda line: None,
) -> TaskBehaviour:
    """Measure the behaviour of every member of ``task`` (see the module's text).

    :param grid: the grid.
    :param task: one of its tasks.
    :param gait_episodes: episodes per member for descriptors not in ``summary.json`` (0: none).
    :param noise_floor: measure the state distance's noise floor (re-evaluates members).
    :param log: where progress lines go.
    """
    pops = list(grid.populations[task].values())
    notes: list[str] = []
    out = TaskBehaviour(task, [], [], [], [], _task_metric(pops), notes=notes)
    policies: list[Any | None] = []
    states: list[np.ndarray | None] = []
    missing: list[str] = []
    for pop in pops:
        pop_policies = _policies(pop, missing)
        for k, member in enumerate(pop.members):
            policy = pop_policies[k] if pop_policies is not None else None
            out.methods.append(pop.method)
            out.indices.append(int(member["index"]))
            out.labels.append(f"{pop.method} m{member['index']}")
            policies.append(policy)
            states.append(_states(pop, member, policy))
            try:
                out.descriptors.append(_descriptors(pop, member, policy, gait_episodes))
            except ValueError as exc:  # a task without a foot table: say so once
                out.descriptors.append(None)
                if str(exc) not in notes:
                    notes.append(str(exc))
        out.groups.append((pop.method, len(pop.members)))
    if missing:
        notes.append(f"{task}: no population store for {', '.join(missing)} (population/ was not kept): no pooled "
                     "action distances, gait descriptors or noise floor for them")
    out.gait = gait_distance_matrix(out.descriptors)
    if out.gait is None and any(out.descriptors):
        notes.append(f"{task}: no gait distances ("
                     + ("some members have no gait descriptors" if not all(out.descriptors)
                        else "fewer than two members, or no descriptor every member has varies") + ")")
    elif out.gait is not None and out.gait.left_out:
        notes.append(f"{task}: gait distances leave out {', '.join(out.gait.left_out)} (missing for some member, "
                     "or the same for all)")
    if policies and all(p is not None for p in policies) and all(s is not None for s in states):
        out.action = pooled_uniqueness(policies, states, metric=out.metric)
    if not states or any(s is None for s in states):
        notes.append(f"{task}: some members have neither evaluation states (eval/) nor a policy: no state distances")
        return out
    ppo_rows = out.rows_of(BASELINE)
    reference = ppo_rows or list(range(len(states)))
    out.space_source = "ppo" if ppo_rows else "all members"
    if not ppo_rows:
        notes.append(f"{task}: no {BASELINE} population, so the state space is standardised by all members")
    out.space = StateSpace.fit([states[i] for i in reference])
    out.state = state_distance_matrix(states, out.space)
    log(f"{task}: state distances between {len(states)} members")
    if noise_floor:
        _noise_floor(grid, out, reference, policies, states)
    return out


def _noise_floor(grid: GridResults, out: TaskBehaviour, rows: Sequence[int], policies: Sequence[Any | None],
                 states: Sequence[np.ndarray]) -> None:
    """Each reference member evaluated again under another seed; the MMD to its saved sample."""
    pops = grid.populations[out.task]
    for row in rows:
        if policies[row] is None:
            continue
        pop = pops[out.methods[row]]
        member = next(m for m in pop.members if int(m["index"]) == out.indices[row])
        seed = evaluation_seed(member.get("seed", member["index"])) + NOISE_SEED_OFFSET
        again = evaluate_policy(policies[row], out.task, int(pop.setting("eval_episodes", 10)), seed=seed).states
        out.noise_floors[row] = mmd(states[row], again, out.space)
    if not out.noise_floors:
        out.notes.append(f"{out.task}: no policies to evaluate again, so the state distance's noise floor is unknown")
