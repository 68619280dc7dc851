"""The PPO minibatch loss, written twice: plainly, and as one fused autograd node.

On two CPU cores PPO's update is bound by the number of autograd nodes, not by arithmetic:
the clipped surrogate, the Gaussian log-probability and the clipped value loss are ~40 tiny
ops whose backward costs more than the networks'. :class:`FusedPPOLoss` computes the same
loss in a ``no_grad`` forward and its gradient analytically in one backward node.
:func:`reference_ppo_loss` is the plain autograd version: the tests check the two agree, and
TNB (two reward streams, two gradients) uses it.

Notation per sample ``i``: ``z = (a - mu) * exp(-s)``, ``logp = -z.z/2 - sum(s) - A log(2 pi)/2``,
``r = exp(logp - logp_old)``, normalised advantage ``A_i``, clip ``eps``:

* surrogate ``L = -mean_i min(A r, A clip(r, 1-eps, 1+eps))``. Its derivative in ``r`` is
  ``-A/B`` except where the clipped term is the smaller one (``A > 0, r > 1+eps`` or
  ``A < 0, r < 1-eps``), where it is 0. Then ``dlogp/dmu = z exp(-s)`` and
  ``dlogp/ds = z^2 - 1``.
* entropy ``H = sum(s) + A (1 + log 2 pi) / 2`` (state-independent std): ``dH/ds = 1``.
* value ``V = mean_i max((v - R)^2, (v_c - R)^2) / 2`` with ``v_c = v_old + clip(v - v_old, +-eps)``:
  ``dV/dv = (v - R)/B`` except where the clipped square is the larger and ``v`` is outside the
  clip range, where it is 0.
"""

from __future__ import annotations

import math

import torch

__all__ = ["FusedPPOLoss", "reference_ppo_loss", "normalise_advantages", "gaussian_entropy"]

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


def normalise_advantages(adv: torch.Tensor) -> torch.Tensor:
    return (adv - adv.mean(0)) / (adv.std(0) + 1e-8)


def gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
    """Entropy of a diagonal Gaussian with these log-stds (the same in every state here)."""
    return log_std.sum() + log_std.numel() * (0.5 + _HALF_LOG_2PI)


def reference_ppo_loss(mean, log_std, value, actions, old_logp, adv, ret, old_value, clip, ent_coef, vf_coef, clip_vloss):
    """Plain autograd PPO loss. Shapes: mean/actions ``(B, A)``, the rest ``(B, V)`` or ``(B,)``.

    Returns ``(total, policy_losses (V,), value_loss, entropy, log_ratio (B,))``.
    """
    z = (actions - mean) * torch.exp(-log_std)
    logp = -0.5 * (z * z).sum(-1) - (log_std.sum() + mean.shape[-1] * _HALF_LOG_2PI)
    log_ratio = logp - old_logp
    ratio = log_ratio.exp()[:, None]
    policy = -torch.min(adv * ratio, adv * ratio.clamp(1 - clip, 1 + clip)).mean(0)
    entropy = gaussian_entropy(log_std)
    v_loss = value_losses(value, ret, old_value, clip, clip_vloss).sum()
    total = policy[0] - ent_coef * entropy + vf_coef * v_loss
    return total, policy, v_loss, entropy, log_ratio


def value_losses(value, ret, old_value, clip: float, clip_vloss: bool) -> torch.Tensor:
    """The (optionally clipped) value loss of each head, ``(V,)``, for values ``(B, V)``."""
    if clip_vloss:
        clipped = old_value + (value - old_value).clamp(-clip, clip)
        return 0.5 * torch.max((value - ret).pow(2), (clipped - ret).pow(2)).mean(0)
    return 0.5 * (value - ret).pow(2).mean(0)


class FusedPPOLoss(torch.autograd.Function):
    """One-stream PPO loss with an analytic backward; ``apply`` returns ``(total, policy, value, log_ratio)``.

    Inputs: ``mean (B, A)``, ``log_std (A,)``, ``value (B, 1)`` carry gradients; ``actions (B, A)``,
    ``old_logp (B,)``, normalised ``adv (B, 1)``, ``ret (B, 1)``, ``old_value (B, 1)`` do not.
    """

    @staticmethod
    def forward(ctx, mean, log_std, value, actions, old_logp, adv, ret, old_value, clip, ent_coef, vf_coef, clip_vloss):
        inv_std = torch.exp(-log_std)
        z = (actions - mean) * inv_std
        log_ratio = -0.5 * (z * z).sum(-1) - (log_std.sum() + mean.shape[-1] * _HALF_LOG_2PI) - old_logp
        ratio = log_ratio.exp()
        a = adv[:, 0]
        policy = -torch.min(a * ratio, a * ratio.clamp(1 - clip, 1 + clip)).mean()
        entropy = gaussian_entropy(log_std)
        err = value - ret
        if clip_vloss:
            delta = value - old_value
            clipped_err = old_value + delta.clamp(-clip, clip) - ret
            sq, clipped_sq = err * err, clipped_err * clipped_err
            v_loss = 0.5 * torch.max(sq, clipped_sq).mean()
            # Gradient flows unless the clipped square wins with v outside the clip range.
            v_live = (sq >= clipped_sq) | (delta.abs() < clip)
        else:
            v_loss = 0.5 * (err * err).mean()
            v_live = torch.ones_like(err, dtype=torch.bool)
        # The surrogate's gradient is zero where the clipped term is the (strictly) smaller one.
        p_live = ~(((a > 0) & (ratio > 1 + clip)) | ((a < 0) & (ratio < 1 - clip)))
        ctx.save_for_backward(z, inv_std, ratio, a, p_live, err, v_live)
        ctx.ent_coef, ctx.vf_coef = ent_coef, vf_coef
        total = policy - ent_coef * entropy + vf_coef * v_loss
        return total, policy, v_loss, log_ratio

    @staticmethod
    def backward(ctx, g_total, g_policy, g_value, g_log_ratio):
        z, inv_std, ratio, a, p_live, err, v_live = ctx.saved_tensors
        batch = z.shape[0]
        # d total / d logp_i, through the surrogate (and any use of log_ratio downstream).
        g_policy_total = g_total + g_policy
        d_logp = -(a * ratio * p_live) * (g_policy_total / batch)
        if g_log_ratio is not None:
            d_logp = d_logp + g_log_ratio
        d_logp = d_logp[:, None]
        g_mean = d_logp * z * inv_std
        g_log_std = (d_logp * (z * z - 1.0)).sum(0) - ctx.ent_coef * g_total
        g_val = (ctx.vf_coef * g_total + g_value) * err * v_live / batch
        return g_mean, g_log_std, g_val, None, None, None, None, None, None, None, None, None
