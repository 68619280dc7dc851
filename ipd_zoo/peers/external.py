"""Peers whose actions the caller supplies (its framework runs the frozen policy itself)."""

from __future__ import annotations

__all__ = ["ExternalPeer"]


class ExternalPeer:
    """A peer whose actions the caller supplies at every step (e.g. RLlib runs it itself).

    Pass instances in ``peers=``; ``step`` then requires an action for that ``peer_j``.
    For Discrete tasks the supplied action may be a probability vector (used for D_TV) or an
    integer (compared as a one-hot vector).
    """

    def __repr__(self) -> str:
        return "ExternalPeer()"
