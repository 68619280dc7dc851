"""How one minibatch's PPO loss becomes the parameters' gradients: the plain step and TNB's.

A gradient step takes the agent, its forward pass on the minibatch
(:meth:`~agents.learn.ppo.ActorCritic.forward_pass`), the loss's parts (:func:`~agents.learn.ppo_loss.ppo_loss`)
and the loss settings, and fills the agent's flat gradient vector ``agent.grads``.
:class:`~agents.learn.ppo.PPO` clips the gradients and steps the optimiser after it.

* :func:`ppo_gradient`: the first reward stream's surrogate, every head's value loss.
* :func:`bisector_gradient`: TNB's two streams; all parameters move along the bisector of
  the task and novelty gradients (:func:`bisector`) with the paper's stride (:func:`tnb_step`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, NamedTuple

import numpy as np

from .ppo_loss import MinibatchLoss, output_gradients

if TYPE_CHECKING:
    from .actor_critic import ActorCritic, LayerOutputs

__all__ = ["LossSettings", "GradientStep", "ppo_gradient", "bisector_gradient", "bisector", "tnb_step"]


class LossSettings(NamedTuple):
    """The loss's coefficients for one iteration (the clip range may be annealed)."""

    clip: float
    ent_coef: float
    vf_coef: float
    clip_vloss: bool


#: ``(agent, forward pass, loss parts, settings) -> None``, with ``agent.grads`` filled.
GradientStep = Callable[["ActorCritic", "LayerOutputs", MinibatchLoss, LossSettings], None]


def ppo_gradient(agent: "ActorCritic", forward: "LayerOutputs", loss: MinibatchLoss, settings: LossSettings) -> None:
    """The gradient of the PPO loss: the first stream's surrogate, the entropy bonus and
    every value head's loss.

    :param agent: the actor-critic whose ``grads`` are written.
    :param forward: its forward pass on the minibatch.
    :param loss: the loss's parts on the minibatch.
    :param settings: clip range and coefficients.
    """
    streams = loss.policy.size
    weights = [1.0] + [0.0] * (streams - 1)
    agent.backward_pass(forward, *output_gradients(loss, weights, [settings.vf_coef] * streams, settings.ent_coef))


def bisector_gradient(agent: "ActorCritic", forward: "LayerOutputs", loss: MinibatchLoss, settings: LossSettings) -> None:
    """TNB: every parameter moves along the bisector of the task and novelty gradients.

    As in the official implementation, each objective is a whole PPO loss of its own stream
    (surrogate and value loss; the entropy bonus belongs to the task), differentiated with
    respect to all parameters, actor and critic; the step is :func:`tnb_step`.

    :param agent: the actor-critic whose ``grads`` get the combined gradient.
    :param forward: its forward pass on the minibatch (two value heads: task, novelty).
    :param loss: the loss's parts, two streams.
    :param settings: clip range and coefficients.
    """
    vf = settings.vf_coef
    agent.backward_pass(forward, *output_gradients(loss, [1.0, 0.0], [vf, 0.0], settings.ent_coef))
    task = agent.grads.copy()
    agent.backward_pass(forward, *output_gradients(loss, [0.0, 1.0], [0.0, vf], 0.0))
    agent.grads[:] = tnb_step(task, agent.grads)


def tnb_step(task_grad: np.ndarray, novelty_grad: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """TNB's update: the direction of :func:`bisector` with the stride ``(|g_f| + |g_g|) / 2``.

    The paper fixes the stride to the mean of the two gradients' norms (Section 4 on TNB),
    whatever the angle between them; the official code applies it.

    :param task_grad: flat gradient of the task loss.
    :param novelty_grad: flat gradient of the novelty loss, same shape.
    :param eps: norms below this count as zero (then the task gradient, unscaled).
    """
    direction = bisector(task_grad, novelty_grad, eps)
    norm, nf, ng = (float(np.linalg.norm(g)) for g in (direction, task_grad, novelty_grad))
    if norm < eps or ng < eps or nf < eps:
        return direction
    return direction * ((nf + ng) / (2 * norm))


def bisector(task_grad: np.ndarray, novelty_grad: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """TNB's update direction (paper Eq. 17) from the task and novelty gradients.

    With ``c = cos(g_f, g_g)``:

    * ``c > 0``: ``g_f + |g_f| / |g_g| * g_g``, i.e. ``|g_f|`` times the sum of the unit vectors,
      which points along the bisector of the two;
    * ``c <= 0``: ``g_f - |g_f| / |g_g| * c * g_g``, the task gradient with its component along
      the novelty gradient removed, so the step no longer decreases novelty. (The paper prints
      this branch with a "+"; only the "-" reading satisfies its own feasibility condition,
      Eq. 14, ``g_g . p >= 0``, so that is what is implemented.)

    Works for ascent directions and for loss gradients alike (the rule commutes with negation).

    :param task_grad: flat gradient of the task objective.
    :param novelty_grad: flat gradient of the novelty objective, same shape.
    :param eps: norms below this count as zero: the task gradient is returned.
    """
    nf = float(np.linalg.norm(task_grad))
    ng = float(np.linalg.norm(novelty_grad))
    if nf < eps or ng < eps:  # nothing to bisect: follow the task
        return task_grad.copy()
    cos = float(np.dot(task_grad, novelty_grad)) / (nf * ng)
    if cos > 0:
        return task_grad + (nf / ng) * novelty_grad
    return task_grad - (nf / ng) * cos * novelty_grad
