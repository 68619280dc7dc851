"""A user-facing check for peers brought from elsewhere (in the spirit of SB3's ``check_env``).

``check_peer(peer, "Hopper-v5")`` runs the policy on observations the task really produces and
raises a ``ValueError`` naming the first problem: wrong output shape, non-finite actions,
actions outside the task's bounds (a warning: distances are still defined), a policy that is
not deterministic, or one whose answer for a state depends on the rest of the batch (batch
normalisation left in training mode, hidden state, ...). Silent problems of this kind would
make every uniqueness figure meaningless.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from ..tasks import make_task
from .frozen import as_peer

__all__ = ["check_peer"]


def check_peer(peer: Any, task: Any, *, num_states: int = 64, seed: int = 0, atol: float = 1e-6) -> None:
    """Check that ``peer`` is a usable frozen peer for ``task``.

    :param peer: anything :func:`~ipd_zoo.peers.as_peer` accepts.
    :param task: a Gymnasium id or a zero-argument factory (as in :func:`~ipd_zoo.parallel_env`).
    :param num_states: how many states (from random-action episodes) to test on.
    :param atol: tolerance for "the same action".
    :raises ValueError: naming the problem.
    """
    env = make_task(task)
    try:
        space = env.action_space
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        states = [obs]
        while len(states) < num_states:
            obs, _, terminated, truncated, _ = env.step(space.sample())
            if terminated or truncated:
                obs, _ = env.reset()
            states.append(obs)
    finally:
        env.close()
    batch = np.asarray(states, dtype=np.float64)
    policy = as_peer(peer)
    try:
        actions = np.asarray(policy(batch), dtype=np.float64)
    except Exception as exc:
        raise ValueError(f"the peer failed on a ({num_states}, {batch.shape[1]}) batch of observations: {exc}") from exc
    act_shape = space.shape
    if actions.shape != (num_states, *act_shape):
        raise ValueError(f"the peer returned shape {actions.shape} for {num_states} observations, expected {(num_states, *act_shape)}")
    if not np.isfinite(actions).all():
        raise ValueError("the peer returned NaN or infinite actions")
    if not np.allclose(np.asarray(policy(batch), dtype=np.float64), actions, atol=atol, rtol=0):
        raise ValueError("the peer is not deterministic: two calls on the same states gave different actions")
    one_by_one = np.concatenate([np.asarray(policy(batch[i : i + 1]), dtype=np.float64) for i in range(0, num_states, 7)])
    if not np.allclose(one_by_one, actions[::7], atol=atol, rtol=0):
        raise ValueError(
            "the peer's action for a state depends on the rest of the batch "
            "(batch statistics or hidden state?): a peer must map each observation on its own"
        )
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    if low is not None and ((actions < low - atol) | (actions > high + atol)).any():
        warnings.warn("the peer returns actions outside the task's action bounds", stacklevel=2)
