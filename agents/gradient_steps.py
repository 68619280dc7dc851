"""How one minibatch's PPO loss becomes the parameters' gradients: the plain step and TNB's.

A gradient step takes the agent, the loss's tensors for the minibatch and the loss settings,
fills every parameter's ``.grad`` and returns ``(policy_loss, value_loss, log_ratio)`` for
the diagnostics. :class:`~agents.ppo.PPO` clips the gradients and steps the optimiser after it.

* :func:`ppo_gradient`: one reward stream, the fused loss (:class:`~agents.ppo_loss.FusedPPOLoss`).
* :func:`bisector_gradient`: TNB's two streams; the actor moves along the bisector of the
  task and novelty gradients (:func:`bisector`), the critic learns both value heads.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Callable, NamedTuple, Sequence

import torch

from .ppo_loss import FusedPPOLoss, reference_ppo_loss

if TYPE_CHECKING:
    from .ppo import ActorCritic

__all__ = ["LossSettings", "GradientStep", "ppo_gradient", "bisector_gradient", "bisector"]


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
    """TNB: the actor's gradient along the bisector of the task and novelty surrogates' gradients.

    The entropy bonus belongs to the task side; the critic's gradient is the plain value loss
    of both heads.

    :param agent: the actor-critic whose actor parameters get the combined gradient.
    :param loss_inputs: as for :func:`ppo_gradient`, with two columns in ``value``, ``adv``,
        ``ret`` and ``old_value`` (task, novelty).
    :param settings: clip range and coefficients.
    """
    actor_params = agent.actor_parameters()
    _, pg_losses, v_loss, entropy, log_ratio = reference_ppo_loss(*loss_inputs, *settings)
    pg_loss = pg_losses[0]
    g_task = torch.autograd.grad(pg_loss - settings.ent_coef * entropy, actor_params, retain_graph=True)
    g_nov = torch.autograd.grad(pg_losses[1], actor_params, retain_graph=True, allow_unused=True)
    g_nov = [torch.zeros_like(p) if g is None else g for g, p in zip(g_nov, actor_params)]
    direction = bisector(_flat(g_task), _flat(g_nov))
    (settings.vf_coef * v_loss).backward()
    _assign_flat(actor_params, direction)
    return pg_loss, v_loss, log_ratio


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


def _flat(grads: Sequence[torch.Tensor]) -> torch.Tensor:
    return torch.cat([g.reshape(-1) for g in grads])


def _assign_flat(params: Sequence[torch.Tensor], flat: torch.Tensor) -> None:
    offset = 0
    for p in params:
        n = p.numel()
        p.grad = flat[offset : offset + n].view_as(p).clone()
        offset += n
