"""The PPO loss written plainly in torch: the oracle the numpy update is checked against."""

from __future__ import annotations

import math

import torch

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


def value_losses(value, ret, old_value, clip: float, clip_vloss: bool) -> torch.Tensor:
    """The (optionally clipped) value loss of each head, ``(V,)``, for values ``(B, V)``."""
    if clip_vloss:
        clipped = old_value + (value - old_value).clamp(-clip, clip)
        return 0.5 * torch.max((value - ret).pow(2), (clipped - ret).pow(2)).mean(0)
    return 0.5 * (value - ret).pow(2).mean(0)


def reference_ppo_loss(mean, log_std, value, actions, old_logp, adv, ret, old_value, clip, ent_coef, vf_coef, clip_vloss):
    """Returns ``(total, policy_losses (V,), value_losses (V,), entropy, log_ratio (B,))``;
    ``total`` is the first stream's surrogate, the entropy bonus and every head's value loss."""
    z = (actions - mean) * torch.exp(-log_std)
    logp = -0.5 * (z * z).sum(-1) - (log_std.sum() + mean.shape[-1] * _HALF_LOG_2PI)
    log_ratio = logp - old_logp
    ratio = log_ratio.exp()[:, None]
    policy = -torch.min(adv * ratio, adv * ratio.clamp(1 - clip, 1 + clip)).mean(0)
    entropy = log_std.sum() + log_std.numel() * (0.5 + _HALF_LOG_2PI)
    v_losses = value_losses(value, ret, old_value, clip, clip_vloss)
    total = policy[0] - ent_coef * entropy + vf_coef * v_losses.sum()
    return total, policy, v_losses, entropy, log_ratio
