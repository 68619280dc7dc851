"""PPO's numpy update against torch: backprop through the networks, Adam, gradient clipping,
and the whole minibatch step (loss, clip, optimiser) on the same parameters."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from agents import PPOConfig
from agents.learn.adam import FlatAdam
from agents.learn.gradient_steps import LossSettings, ppo_gradient
from agents.learn.actor_critic import ActorCritic
from agents.learn.ppo import _clip_grad_norm
from agents.learn.ppo_loss import normalise_advantages, ppo_loss
from torch_reference import reference_ppo_loss

CFG = PPOConfig(actor_hidden=(16, 8), critic_hidden=(12,))


def _agent(num_values: int = 1, seed: int = 0) -> ActorCritic:
    torch.manual_seed(seed)
    agent = ActorCritic(5, 3, CFG, num_values)
    with torch.no_grad():  # biases are initialised to 0: make them matter
        for p in agent.parameters():
            p.add_(0.1 * torch.randn_like(p))
    return agent


def test_parameters_live_on_the_flat_vector():
    agent = _agent()
    params = list(agent.parameters())
    assert agent.flat.size == sum(p.numel() for p in params)
    agent.flat.values[:] = 0.25  # a numpy write is a torch write...
    assert all(bool((p == 0.25).all()) for p in params)
    state = copy.deepcopy(_agent(seed=1).state_dict())
    agent.load_state_dict(state)  # ...and loading a checkpoint fills the vector
    np.testing.assert_array_equal(agent.flat.values, torch.cat([t.reshape(-1) for t in state.values()]).numpy())


@pytest.mark.parametrize("num_values", [1, 2])
def test_forward_and_backward_match_autograd(num_values):
    agent = _agent(num_values)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(7, 5)).astype(np.float32)
    g_mean = rng.normal(size=(7, 3)).astype(np.float32)
    g_value = rng.normal(size=(7, num_values)).astype(np.float32)
    g_log_std = rng.normal(size=3).astype(np.float32)

    forward = agent.forward_pass(obs)
    mean_t, value_t = agent.actor(torch.from_numpy(obs)), agent.critic(torch.from_numpy(obs))
    np.testing.assert_allclose(forward.mean, mean_t.detach().numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(forward.value, value_t.detach().numpy(), rtol=1e-5, atol=1e-6)

    agent.backward_pass(forward, g_mean, g_log_std, g_value)
    surrogate = (mean_t * torch.from_numpy(g_mean)).sum() + (value_t * torch.from_numpy(g_value)).sum() \
        + (agent.log_std * torch.from_numpy(g_log_std)).sum()
    want = torch.autograd.grad(surrogate, list(agent.parameters()))
    for got, w in zip(agent.flat.views(agent.grads), want):
        np.testing.assert_allclose(got, w.numpy(), rtol=1e-4, atol=1e-6)


def test_flat_adam_matches_torch_adam():
    rng = np.random.default_rng(1)
    start = rng.normal(size=50).astype(np.float32)
    ours = start.copy()
    theirs = torch.nn.Parameter(torch.from_numpy(start.copy()))
    adam = FlatAdam(ours, lr=3e-3, eps=1e-5)
    torch_adam = torch.optim.Adam([theirs], lr=3e-3, eps=1e-5)
    for step in range(20):
        grad = rng.normal(size=50).astype(np.float32)
        adam.lr = torch_adam.param_groups[0]["lr"] = 3e-3 * (1 - step / 20)  # PPO anneals it
        adam.step(grad)
        theirs.grad = torch.from_numpy(grad)
        torch_adam.step()
    np.testing.assert_allclose(ours, theirs.detach().numpy(), rtol=1e-5, atol=1e-6)
    assert not np.allclose(ours, start)

    resumed = FlatAdam(np.zeros(50, np.float32), lr=1.0)
    resumed.load_state_dict(torch_adam.state_dict())  # a checkpoint from before the numpy update
    np.testing.assert_allclose(resumed.exp_avg_sq, adam.exp_avg_sq, rtol=1e-5)
    assert resumed.step_count == 20 and resumed.lr == pytest.approx(adam.lr)
    with pytest.raises(ValueError, match="shape"):
        FlatAdam(np.zeros(3, np.float32), lr=1.0).load_state_dict(adam.state_dict())


def test_clip_grad_norm_matches_torch():
    grads = np.random.default_rng(2).normal(size=40).astype(np.float32)
    ours = grads.copy()
    _clip_grad_norm(ours, 0.5)
    p = torch.nn.Parameter(torch.zeros(40))
    p.grad = torch.from_numpy(grads.copy())
    torch.nn.utils.clip_grad_norm_([p], 0.5)
    np.testing.assert_allclose(ours, p.grad.numpy(), rtol=1e-6)
    small = grads * 1e-3
    _clip_grad_norm(small, 0.5)
    np.testing.assert_array_equal(small, grads * 1e-3)  # under the bound: untouched


def test_a_minibatch_step_equals_torch_autograd_clip_and_adam():
    """The numpy step (loss, backprop, clip, Adam) moves the parameters as torch does."""
    agent, twin = _agent(), _agent()
    rng = np.random.default_rng(3)
    b = 32
    obs = rng.normal(size=(b, 5)).astype(np.float32)
    actions = rng.normal(size=(b, 3)).astype(np.float32)
    old_logp = (rng.normal(size=b) - 4.0).astype(np.float32)
    adv = normalise_advantages(rng.normal(size=(b, 1)).astype(np.float32))
    ret = rng.normal(size=(b, 1)).astype(np.float32)
    old_value = rng.normal(size=(b, 1)).astype(np.float32)
    settings = LossSettings(clip=0.2, ent_coef=0.01, vf_coef=0.5, clip_vloss=True)

    adam = FlatAdam(agent.flat.values, lr=1e-2, eps=1e-5)
    torch_params = list(twin.parameters())
    torch_adam = torch.optim.Adam(torch_params, lr=1e-2, eps=1e-5)
    for _ in range(3):
        forward = agent.forward_pass(obs)
        loss = ppo_loss(forward.mean, agent.log_std_np, forward.value, actions, old_logp, adv, ret, old_value,
                        settings.clip, settings.clip_vloss)
        ppo_gradient(agent, forward, loss, settings)
        _clip_grad_norm(agent.grads, 0.5)
        adam.step(agent.grads)

        t = torch.from_numpy
        total, *_ = reference_ppo_loss(twin.actor(t(obs)), twin.log_std, twin.critic(t(obs)), t(actions),
                                       t(old_logp), t(adv), t(ret), t(old_value), *settings)
        torch_adam.zero_grad()
        total.backward()
        torch.nn.utils.clip_grad_norm_(torch_params, 0.5)
        torch_adam.step()
    np.testing.assert_allclose(agent.flat.values, twin.flat.values, rtol=1e-4, atol=1e-5)
    assert not np.allclose(agent.flat.values, _agent().flat.values)
