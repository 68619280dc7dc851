"""The actor-critic networks: a Gaussian policy with a tanh-squashed mean and a critic with one
value head per reward stream, their parameters on one flat vector, computed in numpy."""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np
import torch
import torch.nn as nn

from .mlp import Allocate, FlatParameters, NumpyMLP, _zeros
from .ppo_config import PPOConfig
from .ppo_loss import gaussian_entropy

__all__ = ["ActorCritic", "LayerOutputs"]


def _layer(n_in: int, n_out: int, std: float) -> nn.Linear:
    layer = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, 0.0)
    return layer


def _mlp(n_in: int, hidden: Sequence[int], n_out: int, out_std: float, squash: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [_layer(n_in, h, math.sqrt(2)), nn.Tanh()]
        n_in = h
    layers.append(_layer(n_in, n_out, out_std))
    if squash:
        layers.append(nn.Tanh())
    return nn.Sequential(*layers)


class LayerOutputs(NamedTuple):
    """One forward pass of both networks: every layer's output, for the backward pass."""

    actor: list[np.ndarray]
    critic: list[np.ndarray]

    @property
    def mean(self) -> np.ndarray:
        return self.actor[-1]

    @property
    def value(self) -> np.ndarray:
        return self.critic[-1]


class ActorCritic(nn.Module):
    """Gaussian policy with a tanh-squashed mean, and a critic with one value head per reward stream.

    A ``torch.nn.Module`` for its parameters (initialisation, ``state_dict``, freezing), which
    live on one flat vector (:class:`~agents.learn.mlp.FlatParameters`); training computes on them
    in numpy (:meth:`forward_pass`, :meth:`backward_pass`, :mod:`agents.learn.mlp`).

    :param allocate: where the flat parameter and gradient vectors live (:class:`FlatParameters`;
        ``None``: this process's memory).
    """

    def __init__(self, obs_dim: int, act_dim: int, cfg: PPOConfig, num_values: int = 1,
                 allocate: Allocate | None = None):
        super().__init__()
        self.actor = _mlp(obs_dim, cfg.actor_hidden, act_dim, 0.01, squash=True)
        self.critic = _mlp(obs_dim, cfg.critic_hidden, num_values, 1.0, squash=False)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(cfg.log_std_init)))
        self.flat = FlatParameters(self, allocate or _zeros)
        values, grads = self.flat.views(self.flat.values), self.flat.views(self.flat.grads)
        index = {id(p): i for i, p in enumerate(self.parameters())}

        def numpy_mlp(seq: nn.Sequential, squash: bool) -> NumpyMLP:
            linears = [m for m in seq if isinstance(m, nn.Linear)]
            w = [index[id(m.weight)] for m in linears]
            b = [index[id(m.bias)] for m in linears]
            return NumpyMLP([values[i] for i in w], [values[i] for i in b],
                            [grads[i] for i in w], [grads[i] for i in b], squash)

        self.actor_np = numpy_mlp(self.actor, squash=True)
        self.critic_np = numpy_mlp(self.critic, squash=False)
        self.log_std_np = values[index[id(self.log_std)]]
        self._log_std_grad = grads[index[id(self.log_std)]]

    def critic_slice(self) -> slice:
        """Where the critic's parameters lie in the flat vectors: one contiguous range (the log-std
        and the actor's come first, in ``parameters()`` order)."""
        critic = {id(p) for p in self.critic.parameters()}
        offset, where = 0, []
        for p in self.parameters():
            if id(p) in critic:
                where.append((offset, offset + p.numel()))
            offset += p.numel()
        start, stop = where[0][0], where[-1][1]
        if stop - start != sum(b - a for a, b in where):
            raise RuntimeError("the critic's parameters are not contiguous in the flat vector")
        return slice(start, stop)

    @property
    def grads(self) -> np.ndarray:
        """The flat gradient vector, laid out like the parameters (:meth:`backward_pass` writes it)."""
        return self.flat.grads

    def forward_pass(self, obs: np.ndarray) -> LayerOutputs:
        """Both networks on ``(B, obs_dim)`` float32 observations, in numpy."""
        return LayerOutputs(self.actor_np.forward(obs), self.critic_np.forward(obs))

    def backward_pass(self, forward: LayerOutputs, g_mean: np.ndarray, g_log_std: np.ndarray, g_value: np.ndarray) -> None:
        """Write the gradient of a loss into :attr:`grads`, from its gradients with respect to
        the action mean ``(B, A)``, the log-std ``(A,)`` and the values ``(B, V)``."""
        self.actor_np.backward(forward.actor, g_mean)
        self.critic_np.backward(forward.critic, g_value)
        self._log_std_grad[:] = g_log_std

    def backward_pass_actor(self, actor: list[np.ndarray], g_mean: np.ndarray, g_log_std: np.ndarray) -> None:
        """:meth:`backward_pass`'s actor half (the critic's runs elsewhere, :mod:`agents.learn.critic_process`)."""
        self.actor_np.backward(actor, g_mean)
        self._log_std_grad[:] = g_log_std

    def entropy(self) -> float:
        """Entropy of the policy; the std is state-independent, so it is the same for every state."""
        return gaussian_entropy(self.log_std_np)
