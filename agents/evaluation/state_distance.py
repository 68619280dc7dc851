"""How far apart two members' *behaviours* are: a distance between the states they visit.

Action distances (``D^rho``) compare what two policies would do on the same states; two seeds
of one gait can sit far apart that way while they hop alike. This module compares where the
policies *go*: the distributions of the states their deterministic evaluation episodes visit.

The form, and why:

* **Standardised space.** Observations mix positions (metres, radians) and velocities (tens of
  units), so each dimension is centred and scaled by the task's plain-PPO population
  (:meth:`StateSpace.fit`): one fixed space per task, the same for every method, so distances
  compare across methods.
* **RBF-kernel MMD** (maximum mean discrepancy) between the two empirical distributions, as
  SIPO (Fu et al., NeurIPS 2023) uses for state diversity. With a Gaussian kernel MMD is a
  metric on distributions: zero only for the same distribution, symmetric, and it obeys the
  triangle inequality; it needs no density estimate and no optimal-transport solve, and it is
  smooth in the samples. The V-statistic (biased) form is used: it is the exact MMD between the
  two empirical measures, so it is never negative, and its finite-sample floor is what
  :func:`noise_floor` measures (the same policy under other evaluation seeds).
* **One bandwidth per task**: the median pairwise distance of the reference sample in the
  standardised space (the median heuristic), fixed by :meth:`StateSpace.fit`.

Values lie in ``[0, sqrt(2)]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["StateSpace", "mmd", "state_distance_matrix", "nearest_and_mean", "noise_floor", "thin"]

#: States kept per sample (evenly thinned): the kernel matrices are (n, n).
MAX_STATES = 1000
#: A dimension whose reference std is below this is not scaled (it barely moves).
_MIN_STD = 1e-6


def thin(states: np.ndarray, max_states: int = MAX_STATES) -> np.ndarray:
    """At most ``max_states`` rows of ``states``, evenly spaced (the first and last kept)."""
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2:
        raise ValueError(f"states must be (N, dim), got shape {states.shape}")
    if len(states) <= max_states:
        return states
    return states[np.linspace(0, len(states) - 1, max_states).astype(np.int64)]


@dataclass(frozen=True)
class StateSpace:
    """A task's standardised state space and its kernel bandwidth.

    :param mean: ``(dim,)`` centre of the reference states.
    :param scale: ``(dim,)`` their std (1 where it is below ``1e-6``).
    :param bandwidth: the RBF kernel's length scale in the standardised space.
    """

    mean: np.ndarray
    scale: np.ndarray
    bandwidth: float

    @classmethod
    def fit(cls, reference: Sequence[np.ndarray], *, max_states: int = MAX_STATES) -> "StateSpace":
        """The space of a reference population (e.g. the task's PPO members' states).

        :param reference: one ``(N_i, dim)`` state sample per reference member.
        :param max_states: states per member used for the bandwidth.
        """
        if not reference:
            raise ValueError("StateSpace.fit needs at least one reference sample")
        pooled = np.concatenate([np.asarray(r, dtype=np.float64) for r in reference])
        if pooled.ndim != 2 or len(pooled) < 2:
            raise ValueError(f"reference states must be (N >= 2, dim) arrays, pooled shape {pooled.shape}")
        if not np.all(np.isfinite(pooled)):
            raise ValueError("reference states hold non-finite values")
        mean = pooled.mean(axis=0)
        std = pooled.std(axis=0)
        scale = np.where(std > _MIN_STD, std, 1.0)
        z = thin((pooled - mean) / scale, max_states)
        d = np.sqrt(_squared_distances(z, z))
        off = d[~np.eye(len(z), dtype=bool)]
        bandwidth = float(np.median(off[off > 0])) if np.any(off > 0) else 1.0
        return cls(mean, scale, bandwidth)

    def standardise(self, states: np.ndarray) -> np.ndarray:
        """``states`` in this space; refuses a dimension mismatch or non-finite states."""
        states = np.asarray(states, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != self.mean.shape[0]:
            raise ValueError(f"states of shape {states.shape} do not match a {self.mean.shape[0]}-dim state space")
        if not np.all(np.isfinite(states)):
            raise ValueError("states hold non-finite values")
        return (states - self.mean) / self.scale

    def as_dict(self) -> dict[str, list[float] | float]:
        """The space as plain JSON numbers (for ``summary.json``)."""
        return {"mean": self.mean.tolist(), "scale": self.scale.tolist(), "bandwidth": self.bandwidth}


def _squared_distances(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    sq = (x * x).sum(axis=1)[:, None] + (y * y).sum(axis=1)[None, :] - 2.0 * (x @ y.T)
    return np.maximum(sq, 0.0)


def mmd(x: np.ndarray, y: np.ndarray, space: StateSpace, *, max_states: int = MAX_STATES) -> float:
    """The RBF-kernel MMD between the state samples ``x`` and ``y`` in ``space``.

    ``sqrt(mean k(x, x') + mean k(y, y') - 2 mean k(x, y))`` with
    ``k(a, b) = exp(-|a - b|^2 / (2 h^2))``, ``h = space.bandwidth``, each sample thinned to
    ``max_states`` states.
    """
    zx = thin(space.standardise(x), max_states)
    zy = thin(space.standardise(y), max_states)
    if len(zx) == 0 or len(zy) == 0:
        raise ValueError("mmd needs at least one state in each sample")
    gamma = 1.0 / (2.0 * space.bandwidth**2)
    kxx = np.exp(-gamma * _squared_distances(zx, zx)).mean()
    kyy = np.exp(-gamma * _squared_distances(zy, zy)).mean()
    kxy = np.exp(-gamma * _squared_distances(zx, zy)).mean()
    return float(np.sqrt(max(kxx + kyy - 2.0 * kxy, 0.0)))


def state_distance_matrix(samples: Sequence[np.ndarray], space: StateSpace) -> np.ndarray:
    """``(N, N)`` symmetric matrix of :func:`mmd` between every two samples, zero on the diagonal."""
    n = len(samples)
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            out[i, j] = out[j, i] = mmd(samples[i], samples[j], space)
    return out


def nearest_and_mean(distances: np.ndarray, member: int, reference: Sequence[int]) -> tuple[float, float]:
    """Definition 2's form and the mean form of a member's uniqueness against a reference set.

    :param distances: a distance matrix over all members (e.g. :func:`state_distance_matrix`).
    :param member: the row of the member.
    :param reference: the rows it is compared with (the member itself is left out).
    :returns: ``(min, mean)`` over the reference rows; ``(nan, nan)`` when none is left.
    """
    others = [j for j in reference if j != member]
    if not others:
        return float("nan"), float("nan")
    row = np.asarray(distances)[member, others]
    return float(row.min()), float(row.mean())


def noise_floor(repeats: Sequence[np.ndarray], space: StateSpace) -> float:
    """The distance one policy has from itself: the mean :func:`mmd` between its state samples
    under different evaluation seeds (a distance between members means something only above it).

    :param repeats: two or more state samples of the same policy, each from other seeds.
    """
    if len(repeats) < 2:
        raise ValueError("noise_floor needs at least two samples of the same policy")
    matrix = state_distance_matrix(repeats, space)
    return float(matrix[~np.eye(len(repeats), dtype=bool)].mean())
