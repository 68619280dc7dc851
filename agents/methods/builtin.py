"""The paper's methods: plain PPO, IPD, and Zhang, Yu and Turk's WSR and TNB.

=========  ==========  =======  ===========  ======================================  ======  ========
method     role        peers    constraint   reward streams PPO learns from          heads   update
=========  ==========  =======  ===========  ======================================  ======  ========
``ppo``    baseline    no       --           ``r``                                   1       plain
``ipd``    constraint  yes      ends         ``r``                                   1       plain
``wsr``    shaping     yes      measured     ``r + w (U - offset)``                  1       plain
``tnb``    gradient    yes      measured     ``r`` and the novelty ``U - offset``    2       bisector
=========  ==========  =======  ===========  ======================================  ======  ========

``U`` is the learner's running uniqueness (:attr:`~agents.methods.base.StepSignals.uniqueness`),
or with ``--novelty-signal step`` this step's nearest-peer distance
(:func:`~agents.methods.base.novelty_input`); where it is not finite (no peers, or an env that
does not measure it) the novelty term is 0.
``offset`` is a setting of its own (:class:`~agents.methods.base.ShapingSettings`): 0 by
default, as in the official WSR and TNB runs (``--thres 0.0``: the novelty reward is ``U``
itself), or the threshold ``r0`` for the paper's ``U - r0`` form (``--novelty-offset r0``).
With ``r0`` the novelty reward is negative on every step early in training, which on Hopper
and Walker2d rewards falling sooner.

WSR and TNB are Zhang, Yu and Turk's (*Learning Novel Policies for Tasks*, ICML 2019).
None of them has state of its own or an iteration-end step.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from ..learn.gradient_steps import bisector_gradient
from .base import Method, MethodContext, MethodHooks, ShapingSettings, StepSignals, novelty, novelty_input

__all__ = ["METHODS", "StreamHooks"]


class StreamHooks(MethodHooks):
    """Stateless hooks: the streams are a function of the step and the shaping numbers.

    :param streams: ``(reward, uniqueness, shaping) -> streams``.
    :param shaping: the run's weight and novelty offset.
    :param num_values: value heads.
    """

    def __init__(self, streams: Callable[[np.ndarray, np.ndarray, ShapingSettings], Sequence[np.ndarray]],
                 shaping: ShapingSettings, num_values: int = 1, **kwargs):
        super().__init__(num_values, **kwargs)
        self._streams, self._shaping = streams, shaping

    def streams(self, step: StepSignals) -> Sequence[np.ndarray]:
        return self._streams(step.reward, novelty_input(step, self._shaping.novelty_signal), self._shaping)


def _task_reward(reward: np.ndarray, uniqueness: np.ndarray, shaping: ShapingSettings) -> list[np.ndarray]:
    return [reward]


def _weighted_sum(reward: np.ndarray, uniqueness: np.ndarray, shaping: ShapingSettings) -> list[np.ndarray]:
    return [reward + shaping.weight * novelty(uniqueness, shaping.novelty_offset) if shaping.weight else reward]


def _task_and_novelty(reward: np.ndarray, uniqueness: np.ndarray, shaping: ShapingSettings) -> list[np.ndarray]:
    return [reward, novelty(uniqueness, shaping.novelty_offset)]


def _plain(context: MethodContext) -> MethodHooks:
    return MethodHooks()


def _wsr(context: MethodContext) -> MethodHooks:
    return StreamHooks(_weighted_sum, context.shaping)


def _tnb(context: MethodContext) -> MethodHooks:
    return StreamHooks(_task_and_novelty, context.shaping, num_values=2, gradient_step=bisector_gradient)


METHODS = (
    Method(name="ppo", summary="independent seeds, no peers", role="baseline",
           has_peers=False, enforce=False, hooks=_plain, paper=True),
    Method(name="ipd", summary="episodes end when the member acts too much like the earlier ones", role="constraint",
           has_peers=True, enforce=True, hooks=_plain, paper=True),
    Method(name="wsr", summary="reward r + w (U - r0), episodes never end by the constraint", role="shaping",
           has_peers=True, enforce=False, hooks=_wsr, paper=True),
    Method(name="tnb", summary="task and novelty gradients combined along their bisector", role="gradient",
           has_peers=True, enforce=False, hooks=_tnb, num_values=2, gradient_step=bisector_gradient, paper=True),
)
