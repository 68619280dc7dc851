"""The uniqueness threshold r0 of a run: the paper's per-task value, a number, or measured ("auto")."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ipd_zoo.fileio.jsonio import dumps
from ipd_zoo.store.population import Population

from ..evaluation.rollouts import evaluate_policy, population_uniqueness
from .paper import FALLBACK_THRESHOLD, PAPER, family

__all__ = [
    "AUTO_QUANTILE",
    "DEFAULT_THRESHOLDS",
    "FALLBACK_THRESHOLD",
    "auto_threshold",
    "default_threshold",
    "cache_matches",
    "nearest_neighbour_quantile",
    "store_checksum",
]

#: The paper's thresholds for its networks (Appendix D), by task family (from :data:`~agents.training.paper.PAPER`).
DEFAULT_THRESHOLDS = {name: task.threshold for name, task in PAPER.items()}


def default_threshold(env_id: str) -> float:
    """The paper's threshold for the task family (0.6 Hopper, 1.1 Walker2d, 1.3 HalfCheetah; else 0.5).

    :param env_id: a Gymnasium id such as ``Hopper-v5``.
    """
    return DEFAULT_THRESHOLDS.get(family(env_id), FALLBACK_THRESHOLD)


#: ``--threshold auto`` takes this quantile of the reference members' nearest-neighbour uniqueness.
AUTO_QUANTILE = 0.25


def auto_threshold(
    peers_store: Population, env_id: str, episodes: int = 3, seed: int = 0, quantile: float = AUTO_QUANTILE,
    metric: str = "l2", names: set[str] | None = None,
) -> float:
    """r0 measured on a (plain-PPO) reference population: feasible by construction.

    Each reference member's uniqueness to its nearest other member is measured on its own
    states (``D^rho``, Definition 2); r0 is the ``quantile`` of those values. So at least
    ``1 - quantile`` of independent PPO seeds already clear r0 against the others: a new member
    can satisfy the constraint, and one that copies a reference member cannot. (The mean
    pairwise uniqueness, used before, sits above most nearest-neighbour values and proved
    infeasible on Hopper.)

    :param peers_store: the population to measure (at least two members).
    :param env_id: the task.
    :param episodes: deterministic episodes per member to collect its states.
    :param seed: member ``i`` is evaluated with ``seed + i``.
    :param quantile: in ``[0, 1]``; 0 is the closest pair, 0.5 the median member.
    :param metric: the action distance the run's constraint uses (its ``--metric``).
    :param names: measure only these members (``--peers-min-return``'s kept ones); ``None``: all.
    """
    if not 0.0 <= quantile <= 1.0:
        raise ValueError(f"quantile must be in [0, 1], got {quantile}")
    members = [m for m in peers_store.members() if names is None or m.name in names]
    if len(members) < 2:
        raise ValueError(f"--threshold auto needs at least 2 members in {peers_store.path}, found {len(members)}")
    policies = [m.policy for m in members]
    states = [evaluate_policy(p, env_id, episodes, seed=seed + i).states for i, p in enumerate(policies)]
    return nearest_neighbour_quantile(population_uniqueness(policies, states, metric), quantile)


def nearest_neighbour_quantile(matrix: np.ndarray, quantile: float = AUTO_QUANTILE) -> float:
    """The ``quantile`` of each row's smallest off-diagonal entry (a member's nearest other member)."""
    n = matrix.shape[0]
    if n < 2:
        raise ValueError("nearest-neighbour uniqueness needs at least 2 members")
    off = matrix + np.diag(np.full(n, np.inf))
    return float(np.quantile(off.min(axis=1), quantile))


def store_checksum(store_path: str | Path) -> str:
    """The reference store's identity as far as a measured threshold goes: the sha256 of its
    members' names, indices, promotion and weights digests, in index order.

    It reads what each ``member.json`` records (``weights_sha256``; in format 1 the ``sha256``,
    which was the weights' digest too), not the manifest's bytes, so migrating the store to a
    new format (``python -m ipd_zoo.store.migrate``) keeps it, while adding, removing, promoting
    or retraining a member changes it.

    :param store_path: a population store (``--peers-from``).
    """
    store = Path(store_path)
    manifest = json.loads((store / "manifest.json").read_bytes())
    entries = []
    for entry in sorted(manifest["members"], key=lambda e: e["index"]):
        record = json.loads((store / "members" / entry["name"] / "member.json").read_bytes())
        weights = record.get("weights_sha256") if record.get("version", 1) >= 2 else record.get("sha256")
        entries.append([entry["name"], entry["index"], entry["promoted"], weights])
    return hashlib.sha256(json.dumps(entries, separators=(",", ":")).encode()).hexdigest()


def _manifest_checksums(store: Path) -> set[str]:
    """The sha256 of the manifest as it is and as format 1 wrote it (the identity before
    :func:`store_checksum`, which an ``auto_threshold.json`` from then records)."""
    raw = (store / "manifest.json").read_bytes()
    as_format_1 = dumps({**json.loads(raw), "version": 1})  # the migration changes only the version
    return {hashlib.sha256(raw).hexdigest(), hashlib.sha256(as_format_1).hexdigest()}


def cache_matches(cached: Mapping[str, Any], store_path: str | Path) -> bool:
    """Whether a run's ``auto_threshold.json`` was measured on the store as it is now.

    A cache records ``peers_checksum`` (:func:`store_checksum`); one written before records
    ``store_checksum``, the manifest's sha256, which still matches after the store's migration
    from format 1 (the manifest is compared as format 1 wrote it). A cache with neither is trusted.

    :param cached: the parsed ``auto_threshold.json``.
    :param store_path: the run's ``--peers-from`` store.
    """
    if "peers_checksum" in cached:
        return cached["peers_checksum"] == store_checksum(store_path)
    if "store_checksum" in cached:
        return cached["store_checksum"] in _manifest_checksums(Path(store_path))
    return True
