"""One place that packs a :class:`~ipd_zoo.envs.pipeline.StepResult` into each view's infos.

Per-agent views (ParallelEnv, AEC):

* ``infos["learner"]``: the task's own info plus ``uniqueness`` (``U_t``; ``inf`` with no
  peers and at reset), ``constraint_terminated`` (the constraint ended the episode),
  ``constraint_violated`` (the rule fired, enforced or not) and ``task_terminated``;
* ``infos["peer_j"]``: ``distance``, ``uniqueness``, ``vote`` and ``action`` (the peer's own
  action on ``s_t``; absent under the state metric, which calls no peer policy);
* learner-only views (``peers_as_agents=False``, the single-agent env) put the peers' figures
  into ``infos["learner"]["peers"]`` as arrays: ``distance`` ``(M,)``, ``uniqueness`` ``(M,)``,
  ``vote`` ``(M,)`` and ``action`` ``(M, A)`` (again absent under the state metric).

Reset infos carry the same keys as step infos, of the same types (placeholders: ``inf``
distances and uniqueness, as nothing has been measured yet; no votes; the task's step-only
keys as zeros), so libraries that build specs from the first info (TorchRL) see one shape.
Task values whose type follows the action's dtype (Hopper's ``reward_ctrl``) are float64
numpy scalars at reset and at every step, whatever dtype the action had.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import gymnasium as gym
import numpy as np

from .pipeline import StepResult

__all__ = [
    "learner_info",
    "peer_infos",
    "peers_summary",
    "probe_step_info",
    "reset_learner_info",
    "reset_peer_infos",
    "reset_peers_summary",
    "vector_infos",
    "VECTOR_KEYS",
]


def learner_info(
    task_info: Mapping[str, Any], result: StepResult, k: int, task_terminated: bool, widen: Sequence[str] = ()
) -> dict[str, Any]:
    """The learner's step info: the task's, with the keys ``widen`` names as float64 (see
    :func:`~probe_step_info`), plus the constraint's figures of episode ``k``."""
    info = dict(task_info)
    for key in widen:  # only the few keys whose type follows the action's dtype
        if key in info:
            info[key] = _float64(info[key])
    # ``.item`` gives the Python float / bool directly (one call instead of index + convert)
    info["uniqueness"] = result.uniqueness.item(k)
    info["constraint_terminated"] = result.terminated.item(k)
    info["constraint_violated"] = result.violated.item(k)
    info["task_terminated"] = bool(task_terminated)
    return info


def peer_infos(names: Sequence[str], result: StepResult, k: int) -> dict[str, dict[str, Any]]:
    rows = zip(
        names,
        result.distances.tolist()[k],  # the per-agent views have K = 1: no row view to make
        result.peer_uniqueness.tolist()[k],
        result.votes.tolist()[k],
    )
    if result.peer_actions is None:
        return {name: {"distance": d, "uniqueness": u, "vote": v} for name, d, u, v in rows}
    actions = result.peer_actions[:, k].copy()  # one copy; each peer's row is a view of it
    return {
        name: {"distance": d, "uniqueness": u, "vote": v, "action": a}
        for (name, d, u, v), a in zip(rows, actions)
    }


def peers_summary(result: StepResult, k: int) -> dict[str, np.ndarray]:
    summary = {
        "distance": result.distances[k].copy(),
        "uniqueness": result.peer_uniqueness[k].copy(),
        "vote": result.votes[k].copy(),
    }
    if result.peer_actions is not None:
        summary["action"] = result.peer_actions[:, k].copy()
    return summary


def reset_learner_info(
    task_info: Mapping[str, Any], step_keys: Mapping[str, Any], widen: Sequence[str] = ()
) -> dict[str, Any]:
    """The learner's reset info with every step key: the task's step-only keys as zeros, of
    the type the step gives them (``widen`` as in :func:`learner_info`)."""
    info = {key: _float64(0.0) if key in widen else _zero_like(value) for key, value in step_keys.items()}
    info.update(task_info)
    info["uniqueness"] = math.inf  # nothing measured yet (and with no peers, never)
    info["constraint_terminated"] = False
    info["constraint_violated"] = False
    info["task_terminated"] = False
    return info


def reset_peer_infos(names: Sequence[str], peer_actions: np.ndarray | None) -> dict[str, dict[str, Any]]:
    """``peer_actions`` ``(M, A)``: each peer's action on ``s_0`` (``None``: the state metric's)."""
    infos: dict[str, dict[str, Any]] = {
        name: {"distance": math.inf, "uniqueness": math.inf, "vote": False} for name in names
    }
    if peer_actions is not None:
        for name, action in zip(names, peer_actions):
            infos[name]["action"] = action.copy()
    return infos


def reset_peers_summary(num_peers: int, peer_actions: np.ndarray | None) -> dict[str, np.ndarray]:
    summary = {
        "distance": np.full(num_peers, math.inf),
        "uniqueness": np.full(num_peers, math.inf),
        "vote": np.zeros(num_peers, dtype=bool),
    }
    if peer_actions is not None:
        summary["action"] = peer_actions.copy()
    return summary


#: keys :func:`vector_infos` adds, with their per-episode shapes
VECTOR_KEYS = (
    "uniqueness",  # (K,)
    "constraint_terminated",  # (K,)
    "constraint_violated",  # (K,)
    "task_terminated",  # (K,)
    "peer_distance",  # (K, M)
    "peer_uniqueness",  # (K, M)
    "peer_vote",  # (K, M)
    "peer_action",  # (K, M, A); absent under the state metric
)


def vector_infos(infos: dict[str, Any], result: StepResult, task_terminated: np.ndarray) -> dict[str, Any]:
    """Add the batched figures to a vector env's ``infos`` (in place; returned for chaining)."""
    infos["uniqueness"] = result.uniqueness.copy()
    infos["constraint_terminated"] = result.terminated.copy()
    infos["constraint_violated"] = result.violated.copy()
    infos["task_terminated"] = task_terminated
    infos["peer_distance"] = result.distances.copy()
    infos["peer_uniqueness"] = result.peer_uniqueness.copy()
    infos["peer_vote"] = result.votes.copy()
    if result.peer_actions is not None:
        infos["peer_action"] = result.peer_actions.transpose(1, 0, 2).copy()
    return infos


_float64 = np.float64


def _zero_like(value: Any) -> Any:
    """A zero of the same type (numpy scalars stay numpy scalars: specs are built from types)."""
    if isinstance(value, np.ndarray):
        return np.zeros_like(value)
    if isinstance(value, (bool, int, float, np.generic)):
        return type(value)(0)
    return value


def probe_step_info(task: gym.Env) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The keys (and example values) of ``task.step``'s info, and the keys whose type follows
    the action's dtype, from throw-away steps.

    Views fill the step-only keys at reset so reset and step infos have the same keys. Some
    values are computed from the action (Hopper's ``reward_ctrl`` is float32 for a float32
    action, float64 for a float64 one): probing with both dtypes finds them, and the views
    give those keys as float64 at reset and at every step. The probe reseeds nothing the
    caller relies on: every view resets the task before use.

    :returns: ``(example info, keys to give as float64)``.
    """
    space = task.action_space
    if not isinstance(space, gym.spaces.Box):
        info = _probe(task, space.sample())
        return info, ()
    low = np.where(np.isfinite(space.low), space.low, -1.0)
    high = np.where(np.isfinite(space.high), space.high, 1.0)
    middle = (low + high) / 2
    infos = [_probe(task, middle.astype(dtype)) for dtype in (space.dtype, np.float32, np.float64)]
    narrow = tuple(
        key
        for key in infos[0]
        if any(isinstance(info.get(key), np.floating) and type(info.get(key)) is not np.float64 for info in infos)
    )
    return infos[0], narrow


def _probe(task: gym.Env, action: Any) -> dict[str, Any]:
    try:
        task.reset()
        _, _, _, _, info = task.step(action)
    except Exception:  # a task that cannot be probed keeps its reset keys only
        return {}
    return dict(info)
