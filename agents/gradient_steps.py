"""How one minibatch's PPO loss becomes the parameters' gradients: the plain step and TNB's.

A gradient step takes the agent, the loss's tensors for the minibatch and the loss settings,
fills every parameter's ``.grad`` and returns ``(policy_loss, value_loss, log_ratio)`` for
the diagnostics. :class:`~agents.ppo.PPO` clips the gradients and steps the optimiser after it.

* :func:`ppo_gradient`: one reward stream, the fused loss (:class:`~agents.ppo_loss.FusedPPOLoss`).
* :func:`bisector_gradient`: TNB's two streams; all parameters move along the bisector of
  the task and novelty gradients (:func:`bisector`) with the paper's stride (:func:`tnb_step`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, NamedTuple, Sequence

import torch

from .ppo_loss import FusedPPOLoss, reference_ppo_loss, value_losses

if TYPE_CHECKING:
    from .ppo import ActorCritic

__all__ = ["LossSettings", "GradientStep", "ppo_gradient", "bisector_gradient", "bisector", "tnb_step"]


class LossSettings(NamedTuple):
    """The loss's coefficients for one iteration (the clip range may be annealed)."""

    clip: float
    ent_coef: float
    vf_coef: float
    clip_vloss: bool


#: ``(agent, loss tensors, settings) -> (policy_loss, value_loss, log_ratio)``, with ``.grad`` filled.
GradientStep = Callable[["ActorCritic", Sequence[torch.Tensor], LossSettings], tuple[torch.Tensor, ...]]


def ppo_gradient(agent: "ActorCritic", loss_inputs: Sequence[torch.Tensor], settings: LossSettings):
    """Backpropagate the one-stream PPO loss.

    :param agent: the actor-critic (unused: every gradient flows through ``loss_inputs``).
    :param loss_inputs: ``mean, log_std, value, actions, old_logp, adv, ret, old_value``
        (see :class:`~agents.ppo_loss.FusedPPOLoss`).
    :param settings: clip range and coefficients.
    """
    total, pg_loss, v_loss, log_ratio = FusedPPOLoss.apply(*loss_inputs, *settings)
    total.backward()
    return pg_loss, v_loss, log_ratio


def bisector_gradient(agent: "ActorCritic", loss_inputs: Sequence[torch.Tensor], settings: LossSettings):
    """TNB: every parameter moves along the bisector of the task and novelty gradients.

    As in the official implementation, each objective is a whole PPO loss of its own stream
    (surrogate and value loss; the entropy bonus belongs to the task), differentiated with
    respect to all parameters, actor and critic; the step is :func:`tnb_step`.

    :param agent: the actor-critic whose parameters get the combined gradient.
    :param loss_inputs: as for :func:`ppo_gradient`, with two columns in ``value``, ``adv``,
        ``ret`` and ``old_value`` (task, novelty).
    :param settings: clip range and coefficients.
    """
    params = [p for p in agent.parameters() if p.requires_grad]
    _, pg_losses, v_loss, entropy, log_ratio = reference_ppo_loss(*loss_inputs, *settings)
    value, ret, old_value = loss_inputs[2], loss_inputs[6], loss_inputs[7]
    v_task, v_novelty = value_losses(value, ret, old_value, settings.clip, settings.clip_vloss)
    task = pg_losses[0] - settings.ent_coef * entropy + settings.vf_coef * v_task
    novelty = pg_losses[1] + settings.vf_coef * v_novelty
    g_task = torch.autograd.grad(task, params, retain_graph=True, allow_unused=True)
    g_nov = torch.autograd.grad(novelty, params, allow_unused=True)
    _assign_flat(params, tnb_step(_flat(g_task, params), _flat(g_nov, params)))
    return pg_losses[0], v_loss, log_ratio


def tnb_step(task_grad: torch.Tensor, novelty_grad: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """TNB's update: the direction of :func:`bisector` with the stride ``(|g_f| + |g_g|) / 2``.

    The paper fixes the stride to the mean of the two gradients' norms (Section 4 on TNB),
    whatever the angle between them; the official code applies it.

    :param task_grad: flat gradient of the task loss.
    :param novelty_grad: flat gradient of the novelty loss, same shape.
    :param eps: norms below this count as zero (then the task gradient, unscaled).
    """
    direction = bisector(task_grad, novelty_grad, eps)
    norm = direction.norm()
    if norm < eps or novelty_grad.norm() < eps or task_grad.norm() < eps:
        return direction
    return direction * ((task_grad.norm() + novelty_grad.norm()) / (2 * norm))


def bisector(task_grad: torch.Tensor, novelty_grad: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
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
    nf = task_grad.norm()
    ng = novelty_grad.norm()
    if nf < eps or ng < eps:  # nothing to bisect: follow the task
        return task_grad.clone()
    cos = torch.dot(task_grad, novelty_grad) / (nf * ng)
    if cos > 0:
        return task_grad + (nf / ng) * novelty_grad
    return task_grad - (nf / ng) * cos * novelty_grad


def _flat(grads: Sequence[torch.Tensor | None], params: Sequence[torch.Tensor] | None = None) -> torch.Tensor:
    """One flat vector; a parameter a loss does not reach contributes zeros."""
    if params is None:
        params = grads
    return torch.cat([(torch.zeros_like(p) if g is None else g).reshape(-1) for g, p in zip(grads, params)])


def _assign_flat(params: Sequence[torch.Tensor], flat: torch.Tensor) -> None:
    offset = 0
    for p in params:
        n = p.numel()
        p.grad = flat[offset : offset + n].view_as(p).clone()
        offset += n
