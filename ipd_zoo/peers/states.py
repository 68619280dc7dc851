"""A peer's own states: the sample of states a member visited, which the ``"state"`` metric
compares the learner's states with (docs/mechanics.md, "The state metric").

A :class:`StateSample` holds, for ``N`` states a member visited in its evaluation episodes,
the observation vectors ``obs`` ``(N, obs_dim)``, the time step of each within its episode
``steps`` ``(N,)`` and, where the task exposes them, the simulator's positions ``qpos``
``(N, nq)``. The store saves it as ``states.npz`` beside the weights (docs/file-formats.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

__all__ = ["MAX_STATES", "StateSample", "state_sample_of"]

#: States a sample keeps at most (evenly thinned over its episodes): bounds the file and the
#: state metric's scan, whose cost per step grows with it.
MAX_STATES = 5000


@dataclass(frozen=True, eq=False)
class StateSample:
    """States one policy visited, validated and read-only.

    :param obs: ``(N, obs_dim)`` finite observations, ``N >= 2``.
    :param steps: ``(N,)`` integer time step (from 0) of each state in its episode.
    :param qpos: ``(N, nq)`` the simulator's positions at those states, or ``None``.
    """

    obs: np.ndarray
    steps: np.ndarray
    qpos: np.ndarray | None = None

    def __post_init__(self) -> None:
        obs = np.array(self.obs, dtype=np.float64, copy=True)
        if obs.ndim != 2 or obs.shape[0] < 2 or obs.shape[1] < 1:
            raise ValueError(f"a state sample's obs must be an (N >= 2, obs_dim) array, got shape {obs.shape}")
        if len(obs) > MAX_STATES:
            raise ValueError(f"a state sample holds at most {MAX_STATES} states, got {len(obs)} (thin it first)")
        steps = np.asarray(self.steps)
        if steps.shape != (len(obs),) or not np.issubdtype(steps.dtype, np.integer):
            raise ValueError(f"a state sample's steps must be ({len(obs)},) integers, got {steps.dtype} {steps.shape}")
        steps = steps.astype(np.int64)
        if (steps < 0).any():
            raise ValueError("a state sample's steps must be >= 0")
        qpos = None
        if self.qpos is not None:
            qpos = np.array(self.qpos, dtype=np.float64, copy=True)
            if qpos.ndim != 2 or len(qpos) != len(obs):
                raise ValueError(f"a state sample's qpos must be ({len(obs)}, nq), got shape {qpos.shape}")
        for name, array in (("obs", obs), ("qpos", qpos)):
            if array is not None and not np.isfinite(array).all():
                raise ValueError(f"a state sample's {name} holds NaN or infinite values")
        for name, array in (("obs", obs), ("steps", steps), ("qpos", qpos)):
            if array is not None:
                array.flags.writeable = False
            object.__setattr__(self, name, array)

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    @property
    def obs_dim(self) -> int:
        return int(self.obs.shape[1])

    @classmethod
    def from_visits(
        cls, obs: np.ndarray, steps: np.ndarray, qpos: np.ndarray | None = None, max_states: int = MAX_STATES
    ) -> "StateSample":
        """A sample of at most ``max_states`` of the visited states, evenly spaced (first and last kept).

        :param obs: ``(N, obs_dim)`` every visited observation, in the order visited.
        :param steps: ``(N,)`` their time steps.
        :param qpos: ``(N, nq)`` their positions, or ``None``.
        :param max_states: the bound, at most :data:`MAX_STATES`.
        """
        obs = np.asarray(obs, dtype=np.float64)
        keep = slice(None)
        if len(obs) > max_states:
            keep = np.linspace(0, len(obs) - 1, min(max_states, MAX_STATES)).astype(np.int64)
        return cls(obs[keep], np.asarray(steps)[keep], None if qpos is None else np.asarray(qpos)[keep])

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Name -> array (for ``np.savez``); inverse of :meth:`from_arrays`."""
        arrays = {"obs": self.obs, "steps": self.steps}
        if self.qpos is not None:
            arrays["qpos"] = self.qpos
        return arrays

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> "StateSample":
        """A sample from :meth:`to_arrays`' arrays; anything else in them is refused.

        :raises ValueError: a missing, unknown or invalid array.
        """
        unknown = set(arrays) - {"obs", "steps", "qpos"}
        if unknown or "obs" not in arrays or "steps" not in arrays:
            raise ValueError(f"a state sample holds obs, steps and optionally qpos; got {sorted(arrays)}")
        return cls(arrays["obs"], arrays["steps"], arrays.get("qpos"))


def state_sample_of(peer: Any) -> StateSample | None:
    """The state sample a peer carries: the peer itself if it is one, else its ``states``
    attribute (a :class:`~ipd_zoo.peers.FrozenMLP` loaded from a store that recorded one),
    else ``None``."""
    if isinstance(peer, StateSample):
        return peer
    states = getattr(peer, "states", None)
    return states if isinstance(states, StateSample) else None
