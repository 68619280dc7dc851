"""The population methods, each declared once: what it changes in the environment and in PPO.

=========  =======  ===========  ============================================  ===========  ========
method     peers    constraint   reward streams PPO learns from                value heads  update
=========  =======  ===========  ============================================  ===========  ========
``ppo``    no       --           ``r``                                         1            plain
``ipd``    yes      ends         ``r``                                         1            plain
``wsr``    yes      measured     ``r + w (U - offset)``                        1            plain
``tnb``    yes      measured     ``r`` and the novelty ``U - offset``          2            bisector
=========  =======  ===========  ============================================  ===========  ========

``U`` is the learner's running uniqueness (``infos["uniqueness"]``); where it is not finite
(no peers, or an env that does not measure it) the novelty term is 0. ``offset`` is a setting
of its own (:class:`ShapingSettings`): 0 by default, as in the official WSR and TNB runs
(``--thres 0.0``: the novelty reward is ``U`` itself), or the threshold ``r0`` for the paper's
``U - r0`` form (``--novelty-offset r0``). With ``r0`` the novelty reward is negative on every
step early in training, which on Hopper and Walker2d rewards falling sooner.

WSR and TNB are Zhang, Yu and Turk's (*Learning Novel Policies for Tasks*, ICML 2019).

Adding a method is one entry in :data:`METHODS` (and one test).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .gradient_steps import GradientStep, bisector_gradient, ppo_gradient

__all__ = ["Method", "ShapingSettings", "RewardStreams", "METHODS", "get_method", "novelty"]

#: ``(task reward (K,), uniqueness (K,)) -> streams``: what PPO learns from, one array per value head.
RewardStreams = Callable[[np.ndarray, np.ndarray], Sequence[np.ndarray]]


@dataclass(frozen=True)
class ShapingSettings:
    """The numbers a method's reward streams may use."""

    weight: float = 0.5
    """WSR's weight ``w`` of the novelty term"""
    novelty_offset: float = 0.0
    """subtracted from ``U`` in the novelty term (0: the official runs; r0: the paper's form)"""


def novelty(uniqueness: np.ndarray, offset: float) -> np.ndarray:
    """``U - offset`` where ``U`` is finite, else 0 (nothing to be novel against).

    :param uniqueness: ``(K,)`` running uniqueness of the learner (``inf``/``nan`` when unmeasured).
    :param offset: subtracted from ``U``.
    """
    return np.where(np.isfinite(uniqueness), uniqueness - offset, 0.0)


def _task_reward(reward: np.ndarray, uniqueness: np.ndarray, shaping: ShapingSettings) -> list[np.ndarray]:
    return [reward]


def _weighted_sum(reward: np.ndarray, uniqueness: np.ndarray, shaping: ShapingSettings) -> list[np.ndarray]:
    return [reward + shaping.weight * novelty(uniqueness, shaping.novelty_offset) if shaping.weight else reward]


def _task_and_novelty(reward: np.ndarray, uniqueness: np.ndarray, shaping: ShapingSettings) -> list[np.ndarray]:
    return [reward, novelty(uniqueness, shaping.novelty_offset)]


@dataclass(frozen=True)
class Method:
    """One population method: how it sets up the environment and what PPO learns from."""

    name: str
    summary: str
    """one line for ``--help``"""
    has_peers: bool
    """the member trains against the earlier members (and any seeded peers)"""
    enforce: bool
    """the uniqueness constraint ends episodes (otherwise it is only measured)"""
    streams: Callable[[np.ndarray, np.ndarray, ShapingSettings], Sequence[np.ndarray]]
    """``(reward, uniqueness, shaping) -> reward streams``, one per value head"""
    num_values: int
    """value heads of the critic, one per reward stream"""
    gradient_step: GradientStep
    """how a minibatch's loss becomes the gradients (:mod:`agents.gradient_steps`)"""

    def reward_streams(self, shaping: ShapingSettings) -> RewardStreams:
        """The streams with the run's numbers bound in: the hook :class:`~agents.ppo.PPO` calls each step.

        :param shaping: the weight and novelty offset.
        """

        def streams(reward: np.ndarray, uniqueness: np.ndarray) -> Sequence[np.ndarray]:
            return self.streams(reward, uniqueness, shaping)

        return streams


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method(name="ppo", summary="independent seeds, no peers",
               has_peers=False, enforce=False, streams=_task_reward, num_values=1, gradient_step=ppo_gradient),
        Method(name="ipd", summary="episodes end when the member acts too much like the earlier ones",
               has_peers=True, enforce=True, streams=_task_reward, num_values=1, gradient_step=ppo_gradient),
        Method(name="wsr", summary="reward r + w (U - r0), episodes never end by the constraint",
               has_peers=True, enforce=False, streams=_weighted_sum, num_values=1, gradient_step=ppo_gradient),
        Method(name="tnb", summary="task and novelty gradients combined along their bisector",
               has_peers=True, enforce=False, streams=_task_and_novelty, num_values=2,
               gradient_step=bisector_gradient),
    )
}


def get_method(name: str) -> Method:
    """The method called ``name``, or a ``ValueError`` naming the known ones.

    :param name: ``"ppo"``, ``"ipd"``, ``"wsr"`` or ``"tnb"``.
    """
    try:
        return METHODS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown method {name!r}; expected one of {', '.join(METHODS)}") from None
