"""The ``"state"`` metric's per-step distances: how far the learner's state is from the states
each peer visited (docs/mechanics.md, "The state metric").

``d_j,t = min_{x in X_j} || z_j(s_t) - z_j(x) || / sqrt(D)``: the distance from the learner's
observation ``s_t`` to the nearest state of peer ``j``'s sample ``X_j``, both standardised by
that peer's own sample (``z_j(s) = (s - mean_j) / scale_j``), as a root mean square over the
``D`` dimensions, so a distance of 1 is one of the peer's standard deviations per dimension,
whatever the task's size. Zero on a state the peer visited; it needs no peer policy at all.

The search is an exact linear scan, batched over every peer and episode: one matrix product
of the learner's standardised states with all the peers' (``||z - x||^2 = ||x||^2 - 2 z.x +
||z||^2``, the last term the same for every ``x``), the nearest row per peer by ``argmin``, and
its distance recomputed directly from the two vectors, so a state the peer visited scores
exactly 0. Why not a kd-tree (scipy's ``cKDTree`` was the first version): in the 11 to 17
dimensions of these tasks its query cost grows with the distance to the sample, and a learner
far from its peers (the usual case once it has found its own gait) made its search 2.4 plain
Hopper steps per step against the scan's 0.4 (benchmarks/RESULTS.md, section 8); the scan's
cost is set by the sample's size, wherever the learner is.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..peers.states import StateSample

__all__ = ["StateScorer", "standardisation"]

#: A dimension's scale is at least this fraction of the sample's largest std, and at least
#: ``_MIN_SCALE``: a dimension a peer never moved in would otherwise make every move infinitely far.
_RELATIVE_FLOOR = 1e-3
_MIN_SCALE = 1e-8


def standardisation(sample: StateSample) -> tuple[np.ndarray, np.ndarray]:
    """``(mean, scale)`` ``(obs_dim,)`` of a peer's own sample: the space its distances are taken in.

    :param sample: the peer's states.
    """
    mean = sample.obs.mean(axis=0)
    std = sample.obs.std(axis=0)
    return mean, np.maximum(std, max(_RELATIVE_FLOOR * float(std.max()), _MIN_SCALE))


#: Most entries of the ``(M, K, N)`` product made at once: larger batches (evaluation's) go in chunks.
_CHUNK_ENTRIES = 1 << 22


class StateScorer:
    """Distances ``(K, M)`` from ``K`` learner states to ``M`` peers' state samples.

    :param samples: one sample per peer, all of one observation size.
    :param obs_dim: the task's observation size, checked against every sample.
    """

    def __init__(self, samples: Sequence[StateSample], obs_dim: int):
        if not samples:
            raise ValueError("a StateScorer needs at least one peer's state sample")
        for j, sample in enumerate(samples):
            if sample.obs_dim != obs_dim:
                raise ValueError(f"peer_{j}'s state sample holds observations of size {sample.obs_dim}, the task gives {obs_dim}")
        self.num_peers = len(samples)
        self.obs_dim = int(obs_dim)
        stats = [standardisation(s) for s in samples]
        self._mean = np.stack([m for m, _ in stats])  # (M, D)
        self._inv_scale = 1.0 / np.stack([s for _, s in stats])  # (M, D)
        standardised = [(s.obs - m) * inv for s, m, inv in zip(samples, self._mean, self._inv_scale)]
        # Every peer's states in one (M, N, D) block, shorter samples padded with rows that are never
        # nearest; and the same rows as [-2 x, ||x||^2] so that one product with [z, 1] gives
        # ||x||^2 - 2 z.x, which orders the rows as their distance to z does.
        n = max(len(z) for z in standardised)
        self._states = np.zeros((self.num_peers, n, self.obs_dim))
        self._rows = np.zeros((self.num_peers, self.obs_dim + 1, n))
        for j, z in enumerate(standardised):
            self._states[j, : len(z)] = z
            self._rows[j, :-1, : len(z)] = -2.0 * z.T
            self._rows[j, -1, : len(z)] = np.einsum("nd,nd->n", z, z)
            self._rows[j, -1, len(z):] = np.inf
        self._peer_index = np.arange(self.num_peers)[:, None]  # (M, 1)
        self._norm = 1.0 / math.sqrt(self.obs_dim)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``(K, M)`` distances of the states ``obs`` ``(K, obs_dim)`` to each peer's sample."""
        if np.count_nonzero(np.isfinite(obs)) != obs.size:
            raise ValueError("the learner's observation holds NaN or infinite values: the state metric cannot place it")
        k = obs.shape[0]
        step = max(1, _CHUNK_ENTRIES // (self.num_peers * self._states.shape[1]))
        if k <= step:
            return self._distances(obs)
        return np.concatenate([self._distances(obs[i : i + step]) for i in range(0, k, step)])

    def _distances(self, obs: np.ndarray) -> np.ndarray:
        k, m = obs.shape[0], self.num_peers
        queries = np.ones((m, k, self.obs_dim + 1))
        np.multiply(obs[None] - self._mean[:, None], self._inv_scale[:, None], out=queries[:, :, :-1])
        nearest = np.matmul(queries, self._rows).argmin(axis=2)  # (M, K): ||x||^2 - 2 z.x is least there
        diff = queries[:, :, :-1] - self._states[self._peer_index, nearest]
        out = np.sqrt(np.einsum("mkd,mkd->km", diff, diff))
        out *= self._norm
        return out

    def standardise(self, obs: np.ndarray, peer: int) -> np.ndarray:
        """``obs`` ``(N, obs_dim)`` in peer ``peer``'s standardised space."""
        return (np.asarray(obs, dtype=np.float64) - self._mean[peer]) * self._inv_scale[peer]
