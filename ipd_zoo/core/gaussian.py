"""The inputs of the metrics that compare Gaussian policies (kind ``"gaussian"``, e.g. ``w2``).

Such a metric compares two diagonal Gaussians on one state as the rows ``[mean, std]``
(``2 A`` numbers). The project's actors, and every peer the envs take for such a metric, have a
state-independent std: an ``action_std`` vector of ``A`` positive numbers next to the policy
that gives the mean.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

__all__ = ["check_action_std", "gaussian_rows", "policy_gaussian", "std_of"]


def gaussian_rows(mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """The rows a ``"gaussian"`` metric compares: ``[mean, std]`` along the last axis.

    :param mean: means ``(..., A)``.
    :param std: standard deviations broadcastable to ``mean`` (a state-independent ``(A,)``).
    :return: float64 ``(..., 2 A)``.
    """
    mean = np.asarray(mean, dtype=np.float64)
    return np.concatenate([mean, np.broadcast_to(np.asarray(std, dtype=np.float64), mean.shape)], axis=-1)


def check_action_std(std: Any, act_dim: int, name: str) -> np.ndarray:
    """``std`` as a checked float64 ``(act_dim,)`` array: numbers, finite and > 0.

    :param std: an array-like or a torch tensor.
    :param act_dim: the task's action size.
    :param name: who it belongs to, for the message (``"peer_0"``).
    :raises ValueError: naming ``name`` and what is wrong.
    """
    if hasattr(std, "detach"):  # a torch tensor or parameter
        std = std.detach().cpu().numpy()
    try:
        array = np.asarray(std, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}'s action_std is not an array of numbers: {exc}") from None
    if array.shape != (act_dim,):
        raise ValueError(f"{name}'s action_std has shape {array.shape}, expected ({act_dim},)")
    if not np.isfinite(array).all() or (array <= 0).any():
        raise ValueError(f"{name}'s action_std must be finite and > 0, got {array}")
    return array


def std_of(policy: Any, name: str, act_dim: int) -> np.ndarray:
    """The checked ``action_std`` attribute of ``policy`` (a :class:`~ipd_zoo.peers.FrozenMLP`
    frozen with one, or any object that has it).

    :raises ValueError: it has none (naming ``name``), or it is malformed.
    """
    std = getattr(policy, "action_std", None)
    if std is None:
        raise ValueError(
            f"{name} has no action std, which a metric comparing Gaussian policies (w2) needs: freeze it with action_std= "
            "(members this project trains with --metric w2 carry it) or give the policy an action_std attribute"
        )
    return check_action_std(std, act_dim, name)


def policy_gaussian(policy: Callable[[np.ndarray], Any], states: np.ndarray, name: str) -> np.ndarray:
    """``[mean, std]`` rows ``(N, 2 A)`` of ``policy`` on ``states``: its output is the mean,
    its ``action_std`` the std.

    :param policy: maps ``(N, obs_dim)`` states to means ``(N, A)`` and has ``action_std``.
    :param name: how messages name it.
    """
    mean = np.asarray(policy(states), dtype=np.float64)
    return gaussian_rows(mean, std_of(policy, name, mean.shape[-1]))
