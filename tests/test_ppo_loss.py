"""The fused PPO loss equals the plain autograd loss, in value and in every gradient."""

from __future__ import annotations

import pytest
import torch

from agents.ppo_loss import FusedPPOLoss, normalise_advantages, reference_ppo_loss


def _inputs(seed: int, batch: int = 256, act_dim: int = 3):
    g = torch.Generator().manual_seed(seed)
    mean = torch.randn(batch, act_dim, generator=g, dtype=torch.float64, requires_grad=True)
    log_std = (0.3 * torch.randn(act_dim, generator=g, dtype=torch.float64)).requires_grad_()
    value = torch.randn(batch, 1, generator=g, dtype=torch.float64, requires_grad=True)
    actions = mean.detach() + torch.randn(batch, act_dim, generator=g, dtype=torch.float64)
    with torch.no_grad():
        z = (actions - mean) * torch.exp(-log_std)
        logp = -0.5 * (z * z).sum(-1) - log_std.sum() - 1.5 * torch.log(torch.tensor(2 * torch.pi, dtype=torch.float64))
    old_logp = logp + 0.4 * torch.randn(batch, generator=g, dtype=torch.float64)  # ratios well outside 1 +- clip
    adv = normalise_advantages(torch.randn(batch, 1, generator=g, dtype=torch.float64))
    ret = torch.randn(batch, 1, generator=g, dtype=torch.float64)
    old_value = value.detach() + 0.5 * torch.randn(batch, 1, generator=g, dtype=torch.float64)
    return mean, log_std, value, actions, old_logp, adv, ret, old_value


@pytest.mark.parametrize("clip_vloss", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fused_loss_matches_autograd(seed, clip_vloss):
    settings = (0.2, 0.01, 0.5, clip_vloss)
    args = _inputs(seed)
    ref_total, ref_policy, ref_v, _, ref_log_ratio = reference_ppo_loss(*args, *settings)
    ref_grads = torch.autograd.grad(ref_total, args[:3])

    args = _inputs(seed)
    total, policy, v_loss, log_ratio = FusedPPOLoss.apply(*args, *settings)
    grads = torch.autograd.grad(total, args[:3])

    torch.testing.assert_close(total, ref_total)
    torch.testing.assert_close(policy, ref_policy[0])
    torch.testing.assert_close(v_loss, ref_v)
    torch.testing.assert_close(log_ratio, ref_log_ratio)
    for got, want in zip(grads, ref_grads):
        torch.testing.assert_close(got, want)
    # the data must exercise both sides of each clip, or the test proves little
    ratio = ref_log_ratio.exp()
    assert ((ratio > 1.2) & (args[5][:, 0] > 0)).any() and ((ratio < 0.8) & (args[5][:, 0] < 0)).any()
    assert ((args[2] - args[7]).abs() > 0.2).any()


def test_fused_loss_passes_gradcheck():
    mean, log_std, value, actions, old_logp, adv, ret, old_value = _inputs(7, batch=16)

    def total(m, s, v):
        return FusedPPOLoss.apply(m, s, v, actions, old_logp, adv, ret, old_value, 0.2, 0.01, 0.5, True)[0]

    assert torch.autograd.gradcheck(total, (mean, log_std, value))
