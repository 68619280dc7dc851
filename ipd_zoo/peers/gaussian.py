"""A peer's action std, for the metrics that compare Gaussian policies (``metric="w2"``).

The project's actors are diagonal Gaussians whose std does not depend on the state (a log-std
parameter), so a peer's std is one ``(act_dim,)`` vector, read once when the env is built:

* :class:`~ipd_zoo.peers.FrozenMLP`: its ``action_std`` (the store keeps it in ``weights.npz``);
* any other peer (a callable, a torch module): an ``action_std`` attribute, an array-like or a
  tensor of ``act_dim`` positive numbers, on the object passed in ``peers=``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core.gaussian import std_of
from .frozen import CallablePeer, TorchPeer

__all__ = ["peer_action_std"]


def peer_action_std(peer: Any, name: str, act_dim: int) -> np.ndarray:
    """The checked ``(act_dim,)`` action std of ``peer``.

    :param peer: a peer as :func:`~ipd_zoo.peers.as_peer` returns it (or as given).
    :param name: how messages name it (``"peer_0"``).
    :param act_dim: the task's action size.
    :raises ValueError: no std, or one of the wrong shape, not finite or not positive; the
        message names the peer.
    """
    source = peer.fn if isinstance(peer, CallablePeer) else peer.module if isinstance(peer, TorchPeer) else peer
    return std_of(source, name, act_dim)
