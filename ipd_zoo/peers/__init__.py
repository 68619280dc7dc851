"""Frozen peers: the policies that watch the learner.

* :mod:`~ipd_zoo.peers.frozen` - :class:`FrozenMLP` (the numpy format the store saves),
  :func:`as_peer` (callables and torch modules) and :class:`PeerGroup` (one batched call for
  a whole peer set);
* :mod:`~ipd_zoo.peers.external` - :class:`ExternalPeer`, a peer the caller runs itself;
* :mod:`~ipd_zoo.peers.checker` - :func:`check_peer`, for peers brought from elsewhere;
* :mod:`~ipd_zoo.peers.states` - :class:`StateSample`, the states a peer visited (the ``"state"`` metric).
"""

from .checker import check_peer
from .external import ExternalPeer
from .frozen import ACTIVATIONS, FrozenMLP, PeerGroup, as_peer
from .states import StateSample, state_sample_of

__all__ = ["ACTIVATIONS", "ExternalPeer", "FrozenMLP", "PeerGroup", "StateSample", "as_peer", "check_peer",
           "state_sample_of"]
