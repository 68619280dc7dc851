"""The uniqueness constraint: running uniqueness, peer votes and the termination rule.

Given the per-step distances ``d[k, j]`` of the learner to each peer ``j`` in each of ``K``
parallel episodes, :class:`UniquenessConstraint` keeps, per episode:

* ``u[k, j] = mean_{s<=t} d[k, j]``: uniqueness so far with respect to peer ``j``;
* ``U[k] = min_j u[k, j]``: uniqueness of the learner (distance to the nearest peer);
* a vote per peer: the termination rule evaluated with that peer alone;
* whether the episode must end now.

Rules (``t`` counts the learner's steps from 0, ``r0`` is the threshold, ``tS`` the start step):

=============  ==========================================================================
``cumulative``  ``S_t = sum_{s=tS..t} (U_s - r0)``; end when ``S_t <= -bound`` (official code)
``average``     end when ``t > tS`` and ``U_t < r0`` (the paper's Algorithm 1)
``instant``     end when ``t > tS`` and ``min_j d_t,j < r0`` (Eq. 7 read literally)
=============  ==========================================================================

Vote rules: ``"any"`` ends the episode when the rule fires on ``U`` (for ``average`` and
``instant`` this is exactly "some peer votes"); ``"majority"`` when more than half the peers
vote; ``"all"`` when every peer votes; an integer ``k`` when at least ``k`` peers vote.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Union

import numpy as np

__all__ = ["UniquenessConstraint", "ConstraintStep", "CONSTRAINTS", "VOTE_RULES", "check_vote_rule"]

CONSTRAINTS = ("cumulative", "average", "instant")
VOTE_RULES = ("any", "majority", "all")
VoteRule = Union[str, int]


def check_vote_rule(vote_rule: VoteRule, num_peers: int) -> VoteRule:
    """Validate a vote rule for ``num_peers`` peers; return it unchanged."""
    if isinstance(vote_rule, (bool, np.bool_)):
        raise TypeError("vote_rule must be 'any', 'majority', 'all' or an integer, not a bool")
    if isinstance(vote_rule, (int, np.integer)):
        if num_peers and not 1 <= vote_rule <= num_peers:
            raise ValueError(f"vote_rule={vote_rule} needs 1 <= k <= number of peers ({num_peers})")
        if vote_rule < 1:
            raise ValueError(f"vote_rule={vote_rule} must be at least 1")
        return int(vote_rule)
    if vote_rule not in VOTE_RULES:
        raise ValueError(f"unknown vote_rule {vote_rule!r}; expected one of {VOTE_RULES} or an integer k")
    return vote_rule


@dataclass
class ConstraintStep:
    """What one step of the constraint decided, for ``K`` episodes and ``M`` peers."""

    peer_uniqueness: np.ndarray  #: ``(K, M)`` running mean distance to each peer, ``u_j,t``
    uniqueness: np.ndarray  #: ``(K,)`` ``U_t`` (``inf`` with no peers)
    votes: np.ndarray  #: ``(K, M)`` bool, each peer's vote
    terminated: np.ndarray  #: ``(K,)`` bool, the constraint ends the episode


class UniquenessConstraint:
    """Per-episode bookkeeping of the uniqueness constraint for ``num_envs`` parallel episodes.

    :param num_peers: number of peers ``M`` (0 gives a constraint that never fires).
    :param threshold: ``r0 >= 0``.
    :param start_step: ``tS >= 0``.
    :param rule: ``"cumulative"``, ``"average"`` or ``"instant"``.
    :param bound: ``b > 0`` of the cumulative rule.
    :param vote_rule: ``"any"``, ``"majority"``, ``"all"`` or an integer ``k``.
    :param num_envs: ``K``, number of episodes tracked side by side.
    """

    def __init__(
        self,
        num_peers: int,
        threshold: float,
        start_step: int = 20,
        rule: str = "cumulative",
        bound: float = 0.1,
        vote_rule: VoteRule = "any",
        num_envs: int = 1,
    ):
        threshold = float(threshold)
        if not np.isfinite(threshold) or threshold < 0:
            raise ValueError(f"threshold must be a finite number >= 0, got {threshold}")
        if isinstance(start_step, bool) or int(start_step) != start_step or start_step < 0:
            raise ValueError(f"start_step must be an integer >= 0, got {start_step}")
        if rule not in CONSTRAINTS:
            raise ValueError(f"unknown constraint {rule!r}; expected one of {CONSTRAINTS}")
        bound = float(bound)
        if not np.isfinite(bound) or bound <= 0:
            raise ValueError(f"bound must be a finite number > 0, got {bound}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.num_peers = int(num_peers)
        self.threshold = threshold
        self.start_step = int(start_step)
        self.rule = rule
        self.bound = bound
        self.vote_rule = check_vote_rule(vote_rule, self.num_peers)
        self.num_envs = int(num_envs)
        k, m = self.num_envs, self.num_peers
        # Every buffer is allocated once: at K=1 each numpy call costs more than its arithmetic.
        self._count = np.zeros((k, 1))  # steps taken in the episode, a float column to divide by
        self._dist_sum = np.zeros((k, m))
        # Column m holds the learner's U, so one set of array ops serves peers and learner.
        self._ext = np.zeros((k, m + 1))
        self._margin = np.empty((k, m + 1))
        self._margin_sum = np.zeros((k, m + 1))
        self._fired = np.zeros((k, m + 1), dtype=bool)
        self._active = np.zeros((k, 1), dtype=bool)
        self._warm = False  # every episode is past the start step: no masking needed
        if isinstance(self.vote_rule, int):
            self._min_votes = self.vote_rule
        elif self.vote_rule == "majority":
            self._min_votes = m // 2 + 1
        elif self.vote_rule == "all":
            self._min_votes = m
        else:
            self._min_votes = 0  # "any": decided on U
        self._terminated = self._fired[:, m] if self._min_votes == 0 else np.zeros(k, dtype=bool)
        # "average" and "instant" apply from t > tS, "cumulative" from t >= tS.
        self._first_count = self.start_step + (1 if rule == "cumulative" else 2)
        # The result is a set of views into the buffers, refreshed by every step.
        self._result = ConstraintStep(self._ext[:, :m], self._ext[:, m], self._fired[:, :m], self._terminated)

    @property
    def t(self) -> np.ndarray:
        """``(K,)`` steps taken so far in each episode."""
        return self._count[:, 0].astype(np.int64)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start new episodes: all of them, or those where ``mask`` is true."""
        if mask is None:
            mask = slice(None)
        self._count[mask] = 0.0
        self._dist_sum[mask] = 0.0
        self._margin_sum[mask] = 0.0
        self._warm = False

    def step(self, distances: np.ndarray | None) -> ConstraintStep:
        """Account for the distances ``(K, M)`` of the current step and decide termination.

        The arrays in the result are views into internal buffers, valid until the next call:
        copy what you keep.
        """
        m = self.num_peers
        count = self._count
        count += 1.0  # this step is t = count - 1
        if m == 0:
            k = self.num_envs
            empty = np.zeros((k, 0))
            return ConstraintStep(empty, np.full(k, np.inf), empty.astype(bool), np.zeros(k, dtype=bool))
        result = self._result
        self._dist_sum += distances
        np.divide(self._dist_sum, count, out=result.peer_uniqueness)
        np.minimum.reduce(result.peer_uniqueness, axis=1, out=result.uniqueness)
        if self._warm:
            active = None
        else:
            active = np.greater_equal(count, self._first_count, out=self._active)
            self._warm = bool(active.all())
        r0, ext, fired = self.threshold, self._ext, self._fired
        if self.rule == "cumulative":
            margin = np.subtract(ext, r0, out=self._margin)
            if active is None:
                self._margin_sum += margin
            else:
                np.add(self._margin_sum, margin, out=self._margin_sum, where=active)
            np.less_equal(self._margin_sum, -self.bound, out=fired)  # sums stay 0 before tS: no firing
        else:
            if self.rule == "instant":
                now = self._margin
                now[:, :m] = distances
                np.minimum.reduce(distances, axis=1, out=now[:, m])
                np.less(now, r0, out=fired)
            else:
                np.less(ext, r0, out=fired)
            if active is not None:
                fired &= active
        if self._min_votes:
            np.greater_equal(result.votes.sum(axis=1), self._min_votes, out=self._terminated)
        return result
