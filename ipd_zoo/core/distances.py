"""Policy distances and uniqueness (paper Section 3; docs/mechanics.md).

* per-step distance between deterministic actions: L2 (the official code), L1, or any metric
  added with :func:`~ipd_zoo.core.metrics.register_metric` (looked up in that one registry);
* D_TV between discrete action distributions, ``sum_i |p_i - q_i|``;
* W2 between diagonal Gaussian policies (``w2``): a policy then also has an ``action_std``
  (:mod:`~ipd_zoo.core.gaussian`), and precomputed outputs are ``[mean, std]`` rows;
* the population metric ``D^rho(theta_i, theta_j) = E_{s~rho}[d(theta_i(s), theta_j(s))]``;
* uniqueness ``U(theta | peers) = min_j D^rho(theta, theta_j)`` and the pairwise matrix.

Everything is vectorised over states; the leading axes are batch axes.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from .gaussian import policy_gaussian
from .metrics import MetricNames, check_metric, get_metric

__all__ = [
    "METRICS",
    "action_distance",
    "tv_distance",
    "population_distance",
    "uniqueness",
    "uniqueness_matrix",
    "check_metric",
]

#: Every registered metric's name (a live view of the registry: added metrics appear in it).
METRICS = MetricNames()


def action_distance(a: np.ndarray, b: np.ndarray, metric: str = "l2") -> np.ndarray:
    """Distance between deterministic actions along the last axis (broadcasting the rest).

    :param a: actions ``(..., act_dim)``.
    :param b: actions broadcastable to ``a``.
    :param metric: a registered metric: ``"l2"`` (Euclidean, the default), ``"l1"``, ``"tv"``
        (for probability vectors: ``sum |p - q|``, the paper's D_TV with the factor 1/2 dropped,
        identical to L1), or one added with :func:`~ipd_zoo.core.metrics.register_metric`.
    :return: distances with the last axis reduced.
    :raises ValueError: an unknown metric, naming the registered ones.
    """
    record = get_metric(metric)
    if record.kind == "state":  # not a distance between two actions: refuse rather than compute one
        raise ValueError(
            f"metric {metric!r} compares the learner's states with the states a peer visited, not two actions; "
            "its figures come from the envs' pipeline (ipd_zoo.envs.pipeline.uniqueness_to_peers)"
        )
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if record.builtin:  # they broadcast by themselves
        return record.fn(a, b)
    a, b = np.broadcast_arrays(a, b)  # an added metric is promised inputs of one shape
    out = np.asarray(record.fn(a, b), dtype=np.float64)
    if out.shape != a.shape[:-1]:  # checked at registration on one shape only
        raise ValueError(f"metric {metric!r} gave distances of shape {out.shape} for actions of shape {a.shape}")
    return out


def tv_distance(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``sum_i |p_i - q_i|`` between discrete distributions along the last axis."""
    return action_distance(p, q, "tv")


Policy = Callable[[np.ndarray], np.ndarray]


def _actions(policy: Policy | np.ndarray, states: np.ndarray, metric: str = "l2", name: str = "the policy") -> np.ndarray:
    """What ``metric`` compares of ``policy`` on ``states``: its actions, or for a ``"gaussian"``
    metric its ``[mean, std]`` rows (its output and its ``action_std``)."""
    if isinstance(policy, np.ndarray):  # precomputed actions (or [mean, std] rows) on ``states``
        if policy.shape[0] != states.shape[0]:
            raise ValueError(f"{policy.shape[0]} precomputed actions for {states.shape[0]} states")
        return policy
    if get_metric(metric).kind == "gaussian":
        return policy_gaussian(policy, states, name)
    return np.asarray(policy(states), dtype=np.float64)


def population_distance(
    policy_a: Policy | np.ndarray,
    policy_b: Policy | np.ndarray,
    states: np.ndarray,
    metric: str = "l2",
) -> float:
    """``D^rho(a, b)``: the mean action distance over a batch of states drawn from rho.

    Either policy may be given as the array of its actions on ``states`` already. With a
    ``"gaussian"`` metric (``w2``) each policy needs an ``action_std`` (or is given as its
    ``[mean, std]`` rows).
    """
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2 or states.shape[0] == 0:
        raise ValueError(f"states must be a non-empty (N, obs_dim) batch, got shape {states.shape}")
    a, b = _actions(policy_a, states, metric, "policy_a"), _actions(policy_b, states, metric, "policy_b")
    return float(action_distance(a, b, metric).mean())


def uniqueness(
    policy: Policy | np.ndarray,
    peers: Sequence[Policy | np.ndarray],
    states: np.ndarray,
    metric: str = "l2",
) -> float:
    """``U(policy | peers) = min_j D^rho(policy, peer_j)`` on ``states`` (``inf`` with no peers)."""
    if len(peers) == 0:
        return float("inf")
    states = np.asarray(states, dtype=np.float64)
    mine = _actions(policy, states, metric)
    theirs = np.stack([_actions(p, states, metric, f"peer {j}") for j, p in enumerate(peers)])  # (M, N, A)
    return float(action_distance(theirs, mine, metric).mean(axis=1).min())


def uniqueness_matrix(
    policies: Sequence[Policy],
    states: np.ndarray | Sequence[np.ndarray],
    metric: str = "l2",
) -> np.ndarray:
    """Pairwise ``D^rho`` for a population: entry ``[i, j]`` is the distance on ``states[i]``.

    :param policies: the population (N policies).
    :param states: one shared ``(S, obs_dim)`` batch, or one batch per policy (its own
        state distribution rho_i, as in the paper's uniqueness of policy i).
    :return: ``(N, N)`` matrix with zeros on the diagonal. It is symmetric when one state batch
        is shared; with per-policy batches row i is measured under policy i's states.
    """
    n = len(policies)
    if isinstance(states, np.ndarray) and states.ndim == 2:
        acts = np.stack([_actions(p, states, metric, f"policy {i}") for i, p in enumerate(policies)])  # (N, S, A)
        out = action_distance(acts[:, None], acts[None, :], metric).mean(axis=-1)
    else:
        if len(states) != n:
            raise ValueError(f"{len(states)} state batches for {n} policies")
        out = np.zeros((n, n))
        for i, batch in enumerate(states):  # a loop over policies; states stay vectorised
            batch = np.asarray(batch, dtype=np.float64)
            acts = np.stack([_actions(p, batch, metric, f"policy {j}") for j, p in enumerate(policies)])
            out[i] = action_distance(acts, acts[i], metric).mean(axis=1)
    np.fill_diagonal(out, 0.0)
    return out
