"""The ``"state"`` metric's per-step distances: how far the learner's state is from the states
each peer visited (docs/mechanics.md, "The state metric").

``d_j,t = min_{x in X_j} || z_j(s_t) - z_j(x) || / sqrt(D)``: the distance from the learner's
observation ``s_t`` to the nearest state of peer ``j``'s sample ``X_j``, both standardised by
that peer's own sample (``z_j(s) = (s - mean_j) / scale_j``), as a root mean square over the
``D`` dimensions, so a distance of 1 is one of the peer's standard deviations per dimension,
whatever the task's size. Zero on a state the peer visited; it needs no peer policy at all.

All peers' samples live in one scipy ``cKDTree``: peer ``j``'s standardised states sit at
coordinate ``j * gap`` of an extra axis, far apart, and the learner's state is queried once per
peer (in its standardisation, at that peer's coordinate), so a step is one batched query for
every peer and every episode. A nearest state found in another peer's slab (only possible for a
state farther than ``gap`` from every state of its own peer) is looked up again in that peer's
own tree, so the result is exact.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy.spatial import cKDTree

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
        self._trees = [cKDTree(z) for z in standardised]
        # Slabs far apart: wider than the span of all the samples, so a state near its own peer's
        # sample is always nearest to it; a power of two, so j * gap is exact.
        span = max(float(np.abs(z).max()) for z in standardised)
        self._gap = 2.0 ** math.ceil(math.log2(4.0 * span + 16.0))
        slabs = [np.column_stack([z, np.full(len(z), j * self._gap)]) for j, z in enumerate(standardised)]
        self._owner = np.concatenate([np.full(len(z), j) for j, z in enumerate(standardised)])
        self._tree = cKDTree(np.concatenate(slabs))
        self._offsets = (np.arange(self.num_peers) * self._gap)[:, None]  # (M, 1)
        self._norm = 1.0 / math.sqrt(self.obs_dim)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``(K, M)`` distances of the states ``obs`` ``(K, obs_dim)`` to each peer's sample."""
        if np.count_nonzero(np.isfinite(obs)) != obs.size:
            raise ValueError("the learner's observation holds NaN or infinite values: the state metric cannot place it")
        k, m = obs.shape[0], self.num_peers
        queries = np.empty((m, k, self.obs_dim + 1))
        np.multiply(obs[None] - self._mean[:, None], self._inv_scale[:, None], out=queries[:, :, :-1])
        queries[:, :, -1] = self._offsets
        distances, index = self._tree.query(queries.reshape(m * k, -1))
        distances = distances.reshape(m, k)
        stray = self._owner[index].reshape(m, k) != np.arange(m)[:, None]
        if stray.any():  # a state farther than the gap from its own peer's sample: exact lookup
            for j, row in zip(*np.nonzero(stray)):
                distances[j, row] = self._trees[j].query(queries[j, row, :-1])[0]
        out = distances.T
        out *= self._norm
        return out

    def standardise(self, obs: np.ndarray, peer: int) -> np.ndarray:
        """``obs`` ``(N, obs_dim)`` in peer ``peer``'s standardised space."""
        return (np.asarray(obs, dtype=np.float64) - self._mean[peer]) * self._inv_scale[peer]
