"""What a population method may change in PPO, as PPO sees it: each step's :class:`StepSignals`
and one :class:`MethodHooks` object per member (this base is plain PPO).

They belong to the learner, not to the methods: PPO calls the hooks, and every method
(:mod:`agents.methods`) overrides what it changes. See :mod:`agents.methods.base` for the
entries that build them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from .gradient_steps import GradientStep, ppo_gradient

__all__ = ["StepSignals", "MethodHooks"]


@dataclass(frozen=True)
class StepSignals:
    """What one vector step tells a method, ``(K,)`` arrays (K: the envs)."""

    reward: np.ndarray
    """the task reward"""
    uniqueness: np.ndarray
    """the learner's running uniqueness ``U_t``; not finite where unmeasured (no peers, or an env
    that does not measure it)"""
    constraint_terminated: np.ndarray
    """the constraint ended the episode (an enforced rule)"""
    would_be_terminated: np.ndarray
    """the constraint's rule fired, enforced or only measured"""
    done: np.ndarray
    """the episode ended (terminated or truncated)"""
    distance: np.ndarray | None = None
    """this step's distance to the nearest peer, ``min_j d_t,j`` (what ``U_t`` averages); not finite
    where unmeasured (``None``: the caller gave none, as :meth:`of` without it)"""

    @classmethod
    def from_step(cls, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                  infos: Mapping[str, Any]) -> "StepSignals":
        """Read a vector step's infos (the one place that knows the social env's keys).

        :param reward: ``(K,)`` task reward.
        :param terminated: ``(K,)`` from the vector env's step.
        :param truncated: ``(K,)`` from the vector env's step.
        :param infos: the vector infos; an env without the social keys gives ``nan`` uniqueness
            and no constraint events.
        """
        k = len(reward)
        none = np.zeros(k, dtype=bool)
        peers = infos.get("peer_distance")
        if peers is None or peers.ndim != 2 or peers.shape[1] == 0:
            distance = np.full(k, np.nan)
        else:
            distance = peers.min(axis=1)
        return cls(
            reward=reward,
            uniqueness=infos.get("uniqueness", np.full(k, np.nan)),
            constraint_terminated=infos.get("constraint_terminated", none),
            would_be_terminated=infos.get("constraint_violated", none),
            done=terminated | truncated,
            distance=distance,
        )

    @classmethod
    def of(cls, reward: np.ndarray, uniqueness: np.ndarray, distance: np.ndarray | None = None) -> "StepSignals":
        """Signals with only a reward and a uniqueness (no episode ends): for tests and notebooks.

        :param reward: ``(K,)`` task reward.
        :param uniqueness: ``(K,)`` running uniqueness.
        :param distance: ``(K,)`` this step's nearest-peer distance (``None``: not given).
        """
        none = np.zeros(len(reward), dtype=bool)
        return cls(reward, uniqueness, none, none, none, distance)


class MethodHooks:
    """What a method changes in one member's PPO; this base is plain PPO (override what differs).

    :param num_values: value heads of the critic, one per reward stream.
    :param gradient_step: how a minibatch's loss becomes the gradients.
    """

    def __init__(self, num_values: int = 1, gradient_step: GradientStep = ppo_gradient):
        self.num_values = num_values
        self.gradient_step = gradient_step

    def streams(self, step: StepSignals) -> Sequence[np.ndarray]:
        """The reward streams of one step, one ``(K,)`` array per value head.

        :param step: the step's signals.
        """
        return [step.reward]

    def record_iteration(self, episodes: Mapping[str, float], global_step: int) -> None:
        """Called after each PPO iteration's update, before :meth:`end_iteration`, with what the
        iteration's finished episodes did.

        :param episodes: the iteration's episode statistics (``episode_return_mean``: the task
            return, NaN where no episode finished; ``episodes``; ``early_ratio``; ...).
        :param global_step: environment steps taken so far, this iteration's included.
        """

    def end_iteration(self) -> dict[str, float]:
        """Called after each PPO iteration's update; returns the method's metrics columns."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        """The method's own state (saved in checkpoints); plain numbers and lists."""
        return {}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict`'s output.

        :param state: as saved.
        """

    def metadata(self) -> dict[str, Any]:
        """What the member's metadata records of the method when the member is frozen."""
        return self.state_dict()
