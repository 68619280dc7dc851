"""The state metrics' per-step distances: how far the learner's state is from the states each
peer visited (docs/mechanics.md, "The state metric").

Two forms, both in the space of peer ``j``'s own sample ``X_j`` (``z_j(s) = (s - mean_j) / scale_j``):

* ``"state"`` (form ``nearest``): ``d_j,t = min_{x in X_j} || z_j(s_t) - z_j(x) || / sqrt(D)``, the
  distance from the learner's observation ``s_t`` to the nearest state of the sample, as a root
  mean square over the ``D`` dimensions, so a distance of 1 is one of the peer's standard
  deviations per dimension, whatever the task's size. Zero on a state the peer visited.
* ``"state-kernel"`` (form ``kernel``): ``d_j,t = 1 - mean_{x in X_j} exp(-|| z_j(s_t) - z_j(x) ||^2 / (2 h_j^2))``,
  one minus the Gaussian-kernel similarity of the learner's state to the peer's whole sample, with
  ``h_j`` the median pairwise distance of the peer's standardised states (the median heuristic),
  the mean taken over at most :data:`KERNEL_STATES` of the sample's states, evenly spaced.
  Its mean over the learner's visits is ``1 -`` the cross term of the RBF-MMD between the two
  state distributions, the quantity the report's state diversity measures: where the nearest form
  counts a state a little off every state of the peer's as far, this one asks the learner to leave
  the region where the peer's states lie. In ``[0, 1]``; on the peer's own states it averages
  ``1 - mean_{x, x'} k(x, x')`` (its floor, not 0).

Neither needs a peer policy.

The search is a linear scan, batched over every peer and episode: one float32 matrix product
of the learner's states with all the peers' rows (each peer's standardisation folded into its
rows, so one product serves every peer), the nearest row per peer by ``argmin``, and its
distance recomputed in float64 directly from the two vectors, so a state the peer visited
scores exactly 0 (unless the peer also visited a state within about 1e-3 of it, which float32
cannot tell apart: then that state's distance, as small). Why not a kd-tree (scipy's ``cKDTree`` was the first version): in the 11 to 17
dimensions of these tasks its query cost grows with the distance to the sample, and a learner
far from its peers (the usual case once it has found its own gait) made its search 2.4 plain
Hopper steps per step against the scan's 0.4 (benchmarks/RESULTS.md, section 8); the scan's
cost is set by the sample's size, wherever the learner is.
"""

from __future__ import annotations

import contextlib
import math
from typing import Iterator, Sequence

import numpy as np
from threadpoolctl import ThreadpoolController

from ..peers.states import StateSample

__all__ = ["KERNEL_STATES", "STATE_FORMS", "StateScorer", "kernel_bandwidth", "standardisation"]

#: The state metrics and the scorer's form for each.
STATE_FORMS = {"state": "nearest", "state-kernel": "kernel"}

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


#: States of a peer's sample the kernel form averages over (evenly thinned; deterministic), as many
#: as the report's state distance keeps per member.
KERNEL_STATES = 1000


def _evenly(rows: np.ndarray, most: int) -> np.ndarray:
    """At most ``most`` of ``rows``, evenly spaced (the first and last kept)."""
    if len(rows) <= most:
        return rows
    return rows[np.linspace(0, len(rows) - 1, most).astype(np.int64)]


def kernel_bandwidth(standardised: np.ndarray) -> float:
    """The median pairwise distance of a standardised sample (at most :data:`KERNEL_STATES` rows,
    evenly thinned): the kernel form's ``h_j``.

    :param standardised: ``(N >= 2, D)`` the peer's states in its own standardised space.
    """
    z = _evenly(np.asarray(standardised, dtype=np.float64), KERNEL_STATES)
    sq = np.einsum("nd,nd->n", z, z)
    d2 = np.maximum(sq[:, None] + sq[None, :] - 2.0 * (z @ z.T), 0.0)
    h = float(np.sqrt(np.median(d2[np.triu_indices(len(z), k=1)])))
    # a sample of one repeated state has no spread: any positive scale serves (every distance is then far)
    return h if h > _MIN_SCALE else 1.0


_blas: ThreadpoolController | None = None


@contextlib.contextmanager
def _one_blas_thread() -> Iterator[None]:
    """Run the block with BLAS on one thread, then give the caller's setting back.

    The scan's product is small (a few hundred thousand numbers a step): BLAS's threads only wait
    on each other there, and on a busy machine far longer (on the project's 2-vCPU VM, beside other
    work, two threads made the scan many times slower than one). Limited for the product only (the
    setting is process-wide while it runs) and given back after, so the learner's own BLAS setting
    stands between steps.
    """
    global _blas
    if _blas is None:
        _blas = ThreadpoolController().select(user_api="blas")
    changed = []
    try:
        for lib in _blas.lib_controllers:
            threads = lib.num_threads
            if threads != 1:
                changed.append((lib, threads))
                lib.set_num_threads(1)
        yield
    finally:
        for lib, threads in changed:
            lib.set_num_threads(threads)


#: The score of a padding row: finite (an inf makes float32 BLAS raise its invalid-value flag) and
#: beyond any real row's (a few hundred for standardised states; 1e8 for a state 1e7 away).
_NEVER_NEAREST = 1e30

#: Batches of at most this many states (a vector env's step) keep their buffers between calls.
_KEPT_BATCH = 64

#: Most entries of the ``(M, K, N)`` product made at once: larger batches (evaluation's) go in chunks.
_CHUNK_ENTRIES = 1 << 22


class StateScorer:
    """Distances ``(K, M)`` from ``K`` learner states to ``M`` peers' state samples.

    :param samples: one sample per peer, all of one observation size.
    :param obs_dim: the task's observation size, checked against every sample.
    :param form: ``"nearest"`` (the ``state`` metric) or ``"kernel"`` (``state-kernel``); see the module.
    """

    def __init__(self, samples: Sequence[StateSample], obs_dim: int, form: str = "nearest"):
        if form not in STATE_FORMS.values():
            raise ValueError(f"unknown state-metric form {form!r}; expected one of {sorted(set(STATE_FORMS.values()))}")
        self.form = form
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
        if form == "kernel":  # a broad kernel's mean: 1000 evenly spaced states give it closely, at a fifth of the cost
            standardised = [_evenly(z, KERNEL_STATES) for z in standardised]
        n = max(len(z) for z in standardised)
        self._sample_rows = n
        # Every peer's standardised states in one (M, N, D) block (for the exact distances), shorter
        # samples padded with rows that are never nearest.
        self._states = np.zeros((self.num_peers, n, self.obs_dim))
        # The search folds each peer's standardisation into its rows, so that one product with the
        # learner's raw state serves every peer: with z = (s - m) * inv and w = inv * x,
        # ||z - x||^2 = ||z||^2 + ||x||^2 - 2 z.x and z.x = (s - c).w - (m - c).w for any centre c;
        # ||z||^2 is the same for all of a peer's rows, so [(s - c), 1] . [-2 w, ||x||^2 + 2 (m - c).w]
        # orders the rows as their distance to z does. c (the peers' mean centre) keeps the two
        # terms small, so that float32, which halves the bytes read per step, loses little.
        self._centre = self._mean.mean(axis=0)
        rows = np.zeros((self.obs_dim + 1, self.num_peers, n))
        for j, z in enumerate(standardised):
            self._states[j, : len(z)] = z
            w = z * self._inv_scale[j]
            rows[:-1, j, : len(z)] = -2.0 * w.T
            rows[-1, j, : len(z)] = np.einsum("nd,nd->n", z, z) + 2.0 * (w @ (self._mean[j] - self._centre))
            rows[-1, j, len(z):] = _NEVER_NEAREST
        self._rows = np.ascontiguousarray(rows.reshape(self.obs_dim + 1, self.num_peers * n), dtype=np.float32)
        self._peer_index = np.arange(self.num_peers)[None, :]  # (1, M)
        self._kept: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._norm = 1.0 / math.sqrt(self.obs_dim)
        # the kernel form: -1 / (2 h_j^2) per peer, and each sample's true size (padding rows score 0)
        self._counts = np.array([len(z) for z in standardised], dtype=np.float64)
        self._neg_inv_2h2 = np.array(
            [-0.5 / kernel_bandwidth(z) ** 2 for z in standardised] if form == "kernel" else [], dtype=np.float32
        )

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``(K, M)`` distances of the states ``obs`` ``(K, obs_dim)`` to each peer's sample."""
        if np.count_nonzero(np.isfinite(obs)) != obs.size:
            raise ValueError("the learner's observation holds NaN or infinite values: the state metric cannot place it")
        k = obs.shape[0]
        step = max(1, _CHUNK_ENTRIES // (self.num_peers * self._sample_rows))
        if k <= step:
            return self._distances(obs)
        return np.concatenate([self._distances(obs[i : i + step]) for i in range(0, k, step)])

    def _buffers(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The query and score arrays for ``k`` states, kept for the sizes a stepping env asks
        for: a fresh score array each step is hundreds of kB, and its page faults cost more than
        the product (benchmarks/RESULTS.md section 8)."""
        buffers = self._kept.get(k)
        if buffers is None:
            buffers = (np.ones((k, self.obs_dim + 1), dtype=np.float32),
                       np.empty((k, self.num_peers * self._sample_rows), dtype=np.float32))
            if k <= _KEPT_BATCH:
                self._kept[k] = buffers
        return buffers

    def _distances(self, obs: np.ndarray) -> np.ndarray:
        k = obs.shape[0]
        queries, scores = self._buffers(k)
        np.subtract(obs, self._centre, out=queries[:, :-1], casting="unsafe")
        with _one_blas_thread():
            if self.form == "kernel":
                # a row at a time: a batched product may round a row differently from the same row
                # alone, and the kernel form uses these float32 scores as its distances (the nearest
                # form only orders them), so every view and batch size gives the same number
                for i in range(k):
                    np.dot(queries[i], self._rows, out=scores[i])
            else:
                np.matmul(queries, self._rows, out=scores)
        scores = scores.reshape(k, self.num_peers, self._sample_rows)
        diff = (obs[:, None, :] - self._mean[None]) * self._inv_scale[None]  # (K, M, D): z_j(s)
        if self.form == "kernel":
            return self._kernel(scores, diff)
        nearest = scores.argmin(axis=2)  # (K, M)
        # The nearest row is picked in float32 (rows whose squared distances differ by less than
        # about 1e-5 may swap); its distance is then computed exactly, in float64, from the two vectors.
        diff -= self._states[self._peer_index, nearest]
        out = np.sqrt(np.einsum("kmd,kmd->km", diff, diff))
        out *= self._norm
        return out

    def _kernel(self, scores: np.ndarray, z: np.ndarray) -> np.ndarray:
        """``1 - mean_x k(z_j(s), z_j(x))`` from the scan's scores (``||x||^2 - 2 z.x`` per row).

        Adding ``||z||^2`` makes each score the squared distance (float32: a few 1e-5 relative,
        far below the kernel's scale, ``h_j^2`` of order ``D``); padding rows stay at 1e30 and
        give a kernel of exactly 0.
        """
        sq = scores  # the kept buffer, worked in place: a fresh (K, M, N) array each step costs page faults
        sq += np.einsum("kmd,kmd->km", z, z).astype(np.float32)[:, :, None]
        np.maximum(sq, 0.0, out=sq)
        sq *= self._neg_inv_2h2[None, :, None]
        np.exp(sq, out=sq)
        similarity = sq.sum(axis=2, dtype=np.float64) / self._counts[None, :]
        return np.clip(1.0 - similarity, 0.0, 1.0)

    def standardise(self, obs: np.ndarray, peer: int) -> np.ndarray:
        """``obs`` ``(N, obs_dim)`` in peer ``peer``'s standardised space."""
        return (np.asarray(obs, dtype=np.float64) - self._mean[peer]) * self._inv_scale[peer]
