"""The numpy PPO loss and its analytic output gradients equal torch autograd on the plain loss."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.learn.ppo_loss import normalise_advantages, output_gradients, ppo_loss
from torch_reference import reference_ppo_loss


def _inputs(seed: int, batch: int = 256, act_dim: int = 3, streams: int = 1):
    g = torch.Generator().manual_seed(seed)
    randn = lambda *shape: torch.randn(*shape, generator=g, dtype=torch.float64)  # noqa: E731
    mean = randn(batch, act_dim).requires_grad_()
    log_std = (0.3 * randn(act_dim)).requires_grad_()
    value = randn(batch, streams).requires_grad_()
    actions = mean.detach() + randn(batch, act_dim)
    with torch.no_grad():
        z = (actions - mean) * torch.exp(-log_std)
        logp = -0.5 * (z * z).sum(-1) - log_std.sum() - 1.5 * torch.log(torch.tensor(2 * torch.pi, dtype=torch.float64))
    old_logp = logp + 0.4 * randn(batch)  # ratios well outside 1 +- clip
    adv = torch.from_numpy(normalise_advantages(randn(batch, streams).numpy()))
    ret = randn(batch, streams)
    old_value = value.detach() + 0.5 * randn(batch, streams)
    return mean, log_std, value, actions, old_logp, adv, ret, old_value


def _numpy(tensors):
    return [t.detach().numpy() for t in tensors]


@pytest.mark.parametrize("clip_vloss", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_loss_and_output_gradients_match_autograd(seed, clip_vloss):
    clip, ent, vf = 0.2, 0.01, 0.5
    args = _inputs(seed)
    total, policy, v_losses, entropy, log_ratio = reference_ppo_loss(*args, clip, ent, vf, clip_vloss)
    want = torch.autograd.grad(total, args[:3])

    loss = ppo_loss(*_numpy(args), clip, clip_vloss)
    got = output_gradients(loss, [1.0], [vf], ent)

    np.testing.assert_allclose(loss.policy, policy.detach().numpy(), rtol=1e-10)
    np.testing.assert_allclose(loss.value, v_losses.detach().numpy(), rtol=1e-10)
    assert loss.entropy == pytest.approx(float(entropy.detach()))
    np.testing.assert_allclose(loss.log_ratio, log_ratio.detach().numpy(), rtol=1e-10)
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w.numpy(), rtol=1e-9, atol=1e-12)
    # the data must exercise both sides of each clip, or the test proves little
    ratio = log_ratio.exp()
    assert ((ratio > 1.2) & (args[5][:, 0] > 0)).any() and ((ratio < 0.8) & (args[5][:, 0] < 0)).any()
    assert ((args[2] - args[7]).abs() > 0.2).any()


def test_two_streams_weigh_each_stream_and_head():
    """TNB's objectives: the novelty stream alone (no entropy), and a mix of both."""
    clip, vf = 0.2, 0.5
    args = _inputs(3, batch=64, streams=2)
    _, policy, v_losses, _, _ = reference_ppo_loss(*args, clip, 0.0, vf, True)
    loss = ppo_loss(*_numpy(args), clip, True)
    for pw, vw, ent in (([0.0, 1.0], [0.0, vf], 0.0), ([0.3, 0.7], [vf, 2.0], 0.05)):
        entropy = args[1].sum()  # the constant part of the entropy has no gradient
        objective = (torch.tensor(pw, dtype=torch.float64) * policy).sum() - ent * entropy \
            + (torch.tensor(vw, dtype=torch.float64) * v_losses).sum()
        want = torch.autograd.grad(objective, args[:3], retain_graph=True)
        for g, w in zip(output_gradients(loss, pw, vw, ent), want):
            np.testing.assert_allclose(g, w.numpy(), rtol=1e-9, atol=1e-12)


def test_normalised_advantages_have_zero_mean_and_unit_sample_std():
    adv = np.random.default_rng(0).normal(3.0, 5.0, size=(64, 2)).astype(np.float32)
    z = normalise_advantages(adv)
    assert z.dtype == np.float32
    np.testing.assert_allclose(z.mean(0), 0.0, atol=1e-5)
    np.testing.assert_allclose(z.std(0, ddof=1), 1.0, rtol=1e-5)
