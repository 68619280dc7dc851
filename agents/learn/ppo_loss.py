"""The PPO minibatch loss and its gradient with respect to the networks' outputs, in numpy.

The networks' own backward pass is :meth:`agents.learn.mlp.NumpyMLP.backward`; this module gives
it the gradient of the loss with respect to the outputs (the action mean, the log-std and the
values), computed analytically. ``tests/torch_reference.py`` holds the same loss written
plainly in torch, and the tests check that autograd agrees with every gradient here.

Notation per sample ``i``: ``z = (a - mu) * exp(-s)``, ``logp = -z.z/2 - sum(s) - A log(2 pi)/2``,
``r = exp(logp - logp_old)``, normalised advantage ``A_i``, clip ``eps``, minibatch size ``B``:

* surrogate ``L = -mean_i min(A r, A clip(r, 1-eps, 1+eps))``. Its derivative in ``logp_i``
  is ``-A r / B`` except where the clipped term is the (strictly) smaller one
  (``A > 0, r > 1+eps`` or ``A < 0, r < 1-eps``), where it is 0. Then ``dlogp/dmu = z exp(-s)``
  and ``dlogp/ds = z^2 - 1``.
* entropy ``H = sum(s) + A (1 + log 2 pi) / 2`` (state-independent std): ``dH/ds = 1``.
* value ``V = mean_i max((v - R)^2, (v_c - R)^2) / 2`` with ``v_c = v_old + clip(v - v_old, +-eps)``:
  ``dV/dv = (v - R)/B`` except where the clipped square is the larger and ``v`` is outside the
  clip range, where it is 0.

With several reward streams (TNB), each stream ``v`` has its own advantages, surrogate and
value head; :func:`output_gradients` weighs them into one objective.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

__all__ = ["MinibatchLoss", "Surrogate", "ValueLoss", "ppo_loss", "surrogate_loss", "value_loss", "output_gradients",
           "policy_gradients", "value_gradient", "normalise_advantages", "gaussian_entropy"]

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


def normalise_advantages(adv: np.ndarray) -> np.ndarray:
    """Per column: zero mean, unit (sample) standard deviation."""
    return (adv - adv.mean(0)) / (adv.std(0, ddof=1) + 1e-8)


def gaussian_entropy(log_std: np.ndarray) -> float:
    """Entropy of a diagonal Gaussian with these log-stds (the same in every state here)."""
    return float(log_std.sum()) + log_std.size * (0.5 + _HALF_LOG_2PI)


class MinibatchLoss(NamedTuple):
    """The loss's parts on one minibatch and what their gradients need."""

    policy: np.ndarray  #: ``(V,)`` clipped surrogate loss of each stream
    value: np.ndarray  #: ``(V,)`` value loss of each head
    entropy: float
    log_ratio: np.ndarray  #: ``(B,)`` ``logp - logp_old``
    d_logp: np.ndarray  #: ``(B, V)`` d policy_v / d logp_i
    d_value: np.ndarray  #: ``(B, V)`` d value_v / d v_iv
    d_logp_d_mean: np.ndarray  #: ``(B, A)`` ``z exp(-s)``
    d_logp_d_log_std: np.ndarray  #: ``(B, A)`` ``z^2 - 1``


class ValueLoss(NamedTuple):
    """The value heads' loss on one minibatch and its gradient (the critic's half of the loss)."""

    value: np.ndarray  #: ``(V,)`` value loss of each head
    d_value: np.ndarray  #: ``(B, V)`` d value_v / d v_iv


class Surrogate(NamedTuple):
    """The policy's half of the loss on one minibatch (the actor's half of a minibatch step)."""

    policy: np.ndarray  #: ``(V,)`` clipped surrogate loss of each stream
    entropy: float
    log_ratio: np.ndarray  #: ``(B,)`` ``logp - logp_old``
    d_logp: np.ndarray  #: ``(B, V)`` d policy_v / d logp_i
    d_logp_d_mean: np.ndarray  #: ``(B, A)`` ``z exp(-s)``
    d_logp_d_log_std: np.ndarray  #: ``(B, A)`` ``z^2 - 1``


def ppo_loss(
    mean: np.ndarray,
    log_std: np.ndarray,
    value: np.ndarray,
    actions: np.ndarray,
    old_logp: np.ndarray,
    adv: np.ndarray,
    ret: np.ndarray,
    old_value: np.ndarray,
    clip: float,
    clip_vloss: bool,
) -> MinibatchLoss:
    """The PPO loss's parts. Shapes: ``mean``/``actions`` ``(B, A)``; ``log_std`` ``(A,)``;
    ``old_logp`` ``(B,)``; ``value``, normalised ``adv``, ``ret``, ``old_value`` ``(B, V)``."""
    policy = surrogate_loss(mean, log_std, actions, old_logp, adv, clip)
    values = value_loss(value, ret, old_value, clip, clip_vloss, mean.dtype)
    return MinibatchLoss(policy.policy, values.value, policy.entropy, policy.log_ratio, policy.d_logp,
                         values.d_value, policy.d_logp_d_mean, policy.d_logp_d_log_std)


def surrogate_loss(mean: np.ndarray, log_std: np.ndarray, actions: np.ndarray, old_logp: np.ndarray,
                   adv: np.ndarray, clip: float) -> Surrogate:
    """The policy's part of :func:`ppo_loss`: the clipped surrogate of each stream and what its
    gradient needs (shapes as there)."""
    batch = mean.shape[0]
    inv_std = np.exp(-log_std)
    z = (actions - mean) * inv_std
    log_ratio = -0.5 * np.einsum("ij,ij->i", z, z) - (float(log_std.sum()) + mean.shape[1] * _HALF_LOG_2PI) - old_logp
    ratio = np.exp(log_ratio)[:, None]
    clipped_ratio = np.clip(ratio, 1 - clip, 1 + clip)
    policy = -np.minimum(adv * ratio, adv * clipped_ratio).mean(0)
    # The surrogate's gradient is zero where the clipped term is the (strictly) smaller one.
    p_dead = ((adv > 0) & (ratio > 1 + clip)) | ((adv < 0) & (ratio < 1 - clip))
    d_logp = np.where(p_dead, 0.0, adv * ratio * (-1.0 / batch)).astype(mean.dtype, copy=False)
    return Surrogate(policy, gaussian_entropy(log_std), log_ratio, d_logp, z * inv_std, z * z - 1.0)


def value_loss(value: np.ndarray, ret: np.ndarray, old_value: np.ndarray, clip: float, clip_vloss: bool,
               dtype: np.dtype) -> ValueLoss:
    """The value heads' part of :func:`ppo_loss` (the same operations), on its own: the critic's
    half of a minibatch step needs nothing else (:mod:`agents.learn.critic_process`).

    :param dtype: of the gradient (the networks' float type).
    """
    batch = value.shape[0]
    err = value - ret
    if clip_vloss:
        delta = value - old_value
        clipped_err = old_value + np.clip(delta, -clip, clip) - ret
        sq, clipped_sq = err * err, clipped_err * clipped_err
        v_loss = 0.5 * np.maximum(sq, clipped_sq).mean(0)
        # Gradient flows unless the clipped square wins with v outside the clip range.
        v_live = (sq >= clipped_sq) | (np.abs(delta) < clip)
        d_value = np.where(v_live, err * (1.0 / batch), 0.0).astype(dtype, copy=False)
    else:
        v_loss = 0.5 * (err * err).mean(0)
        d_value = err * (1.0 / batch)
    return ValueLoss(v_loss, d_value)


def output_gradients(
    loss: MinibatchLoss, policy_weights: Sequence[float], value_weights: Sequence[float], ent_coef: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gradients of ``sum_v pw_v policy_v - ent_coef * entropy + sum_v vw_v value_v``.

    Returns ``(d/d mean (B, A), d/d log_std (A,), d/d value (B, V))``.

    :param loss: from :func:`ppo_loss`.
    :param policy_weights: weight of each stream's surrogate.
    :param value_weights: weight of each head's value loss.
    :param ent_coef: entropy bonus coefficient.
    """
    g_mean, g_log_std = policy_gradients(loss, policy_weights, ent_coef)
    return g_mean, g_log_std, value_gradient(loss.d_value, value_weights, loss.d_logp.dtype)


def policy_gradients(loss: MinibatchLoss | Surrogate, policy_weights: Sequence[float],
                     ent_coef: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`output_gradients`' policy part: ``(d/d mean (B, A), d/d log_std (A,))``."""
    dtype = loss.d_logp.dtype
    g_logp = loss.d_logp @ np.asarray(policy_weights, dtype=dtype)
    g_mean = g_logp[:, None] * loss.d_logp_d_mean
    g_log_std = g_logp @ loss.d_logp_d_log_std - ent_coef
    return g_mean, g_log_std.astype(dtype, copy=False)


def value_gradient(d_value: np.ndarray, value_weights: Sequence[float], dtype: np.dtype) -> np.ndarray:
    """``d/d value (B, V)`` of ``sum_v vw_v value_v``: :func:`output_gradients`' value part.

    :param dtype: of the weights (the networks' float type).
    """
    return d_value * np.asarray(value_weights, dtype=dtype)
