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

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Mapping, Union

import numpy as np

from .metrics import CONSTRAINT_KINDS, MetricNames, check_metric

__all__ = [
    "ConstraintSpec",
    "UniquenessConstraint",
    "ConstraintStep",
    "CONSTRAINTS",
    "VOTE_RULES",
    "check_vote_rule",
]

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


@dataclass(frozen=True)
class ConstraintSpec:
    """Every setting of the uniqueness constraint, validated once and passed through every layer.

    Each field's ``metadata["help"]`` is its one documentation: the command line builds its
    flags from it. ``vote_rule`` is checked against the number of peers where the peers are
    known (:meth:`check_peers`).
    """

    threshold: float = field(default=0.0, metadata={"help": "minimal uniqueness r0 >= 0"})
    start_step: int = field(
        default=20, metadata={"help": "steps of each episode before the constraint applies (tS >= 0)"}
    )
    rule: str = field(
        default="cumulative",
        metadata={
            "help": "termination rule: cumulative margin (official code), running average "
            "(the paper's Algorithm 1) or per step (Eq. 7)",
            "choices": CONSTRAINTS,
        },
    )
    bound: float = field(
        default=0.1, metadata={"help": "b > 0 of the cumulative rule: end when the summed margin <= -b"}
    )
    vote_rule: VoteRule = field(
        default="any",
        metadata={"help": "how peer votes end an episode: any, majority, all, or an integer k (at least k votes)"},
    )
    metric: str = field(
        default="l2",
        metadata={
            "help": "distance between deterministic actions: l2 (official code), l1, w2 (Wasserstein-2 "
            "between the Gaussian policies: needs each peer's and the learner's action std), or a metric "
            "added with ipd_zoo.register_metric (Discrete tasks always use total variation); or state: the "
            "learner's state against the nearest state each peer visited, or state-kernel: one minus its "
            "kernel similarity to all of them (peers that carry a state sample)",
            # read from the metric registry whenever used, so an added metric is a choice
            "choices": MetricNames(CONSTRAINT_KINDS),
        },
    )
    enforce: bool = field(
        default=True,
        metadata={
            "help": "end episodes when the constraint fires (IPD); off, uniqueness and votes are "
            "still measured (the reward-shaping baselines WSR and TNB)"
        },
    )

    def __post_init__(self) -> None:
        threshold = _as_float(self.threshold, "threshold")
        if not np.isfinite(threshold) or threshold < 0:
            raise ValueError(f"threshold must be a finite number >= 0, got {self.threshold}")
        if isinstance(self.start_step, bool) or not _is_integral(self.start_step) or self.start_step < 0:
            raise ValueError(f"start_step must be an integer >= 0, got {self.start_step!r}")
        if self.rule not in CONSTRAINTS:
            raise ValueError(f"unknown constraint {self.rule!r}; expected one of {CONSTRAINTS}")
        bound = _as_float(self.bound, "bound")
        if not np.isfinite(bound) or bound <= 0:
            raise ValueError(f"bound must be a finite number > 0, got {self.bound}")
        check_metric(self.metric, CONSTRAINT_KINDS)
        vote_rule = check_vote_rule(self.vote_rule, 0)
        if not isinstance(self.enforce, (bool, np.bool_)):
            raise TypeError(f"enforce must be True or False, got {self.enforce!r}")
        # Normalised values, so equal settings compare (and serialise) equal.
        object.__setattr__(self, "threshold", threshold)
        object.__setattr__(self, "start_step", int(self.start_step))
        object.__setattr__(self, "bound", bound)
        object.__setattr__(self, "vote_rule", vote_rule)
        object.__setattr__(self, "enforce", bool(self.enforce))

    def check_peers(self, num_peers: int) -> "ConstraintSpec":
        """Raise if ``vote_rule`` cannot work with ``num_peers`` peers; return ``self``."""
        check_vote_rule(self.vote_rule, num_peers)
        return self

    def replace(self, **changes: Any) -> "ConstraintSpec":
        """A copy with some settings changed (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ConstraintSpec":
        unknown = set(data) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown constraint settings {sorted(unknown)}")
        return cls(**data)

    @classmethod
    def resolve(cls, constraint: "ConstraintSpec | None" = None, threshold: float | None = None) -> "ConstraintSpec":
        """The spec a view uses: ``constraint``, or ``threshold=`` alone as its shorthand.

        ``threshold=r0`` is ``ConstraintSpec(threshold=r0)``; with neither, the defaults. Both
        at once is refused (one place for r0), and so is anything but a spec for ``constraint``.

        :param constraint: the settings, or ``None``.
        :param threshold: r0 when no ``constraint`` is given (validated by the spec, nowhere else).
        :raises TypeError: both given, or a ``constraint`` that is not a :class:`ConstraintSpec`.
        """
        if constraint is None:
            return cls() if threshold is None else cls(threshold=threshold)
        if not isinstance(constraint, ConstraintSpec):
            raise TypeError(_not_a_spec(constraint, threshold))
        if threshold is not None:
            raise TypeError(
                f"threshold={threshold!r} and constraint= both give r0: put it in the spec, "
                f"constraint=ConstraintSpec(threshold={threshold!r}, ...), or pass threshold= alone"
            )
        return constraint

    @classmethod
    def refuse_loose_settings(cls, settings: Mapping[str, Any], threshold: float | None = None) -> None:
        """Raise a ``TypeError`` showing the spec to write when ``settings`` holds any field of
        the spec but ``threshold`` (``start_step=20`` given to a view on its own).

        :param settings: keyword arguments a view did not take itself.
        :param threshold: the view's ``threshold=``, shown in the replacement.
        """
        loose = {name: settings[name] for name in _LOOSE_FIELDS if name in settings}
        if loose:
            names = ", ".join(f"{name}=" for name in loose)
            inside = ", ".join(f"{name}={value!r}" for name, value in loose.items())
            r0 = "..." if threshold is None else repr(threshold)
            raise TypeError(
                f"{names} {'is a ConstraintSpec field' if len(loose) == 1 else 'are ConstraintSpec fields'}: "
                f"pass constraint=ConstraintSpec(threshold={r0}, {inside})"
            )


#: The spec's fields a view does not take one by one (``threshold`` is its shorthand).
_LOOSE_FIELDS = tuple(f.name for f in fields(ConstraintSpec) if f.name != "threshold")


def _not_a_spec(constraint: Any, threshold: float | None) -> str:
    r0 = "..." if threshold is None else repr(threshold)
    if isinstance(constraint, str):  # the rule's name, which views once took here
        return (
            f"constraint={constraint!r}: constraint= takes a ConstraintSpec, not a rule name; "
            f"pass constraint=ConstraintSpec(threshold={r0}, rule={constraint!r})"
        )
    return f"constraint must be a ConstraintSpec or None, got {type(constraint).__name__}"


def _as_float(value: Any, name: str) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a number, not a bool")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {value!r}") from None


def _is_integral(value: Any) -> bool:
    try:
        return int(value) == value
    except (TypeError, ValueError):
        return False


@dataclass
class ConstraintStep:
    """What one step of the constraint decided, for ``K`` episodes and ``M`` peers."""

    peer_uniqueness: np.ndarray  #: ``(K, M)`` running mean distance to each peer, ``u_j,t``
    uniqueness: np.ndarray  #: ``(K,)`` ``U_t`` (``inf`` with no peers)
    votes: np.ndarray  #: ``(K, M)`` bool, each peer's vote
    terminated: np.ndarray  #: ``(K,)`` bool, the constraint ends the episode


class UniquenessConstraint:
    """Per-episode bookkeeping of the uniqueness constraint for ``num_envs`` parallel episodes.

    :param spec: the settings (threshold, start step, rule, bound, vote rule).
    :param num_peers: number of peers ``M`` (0 gives a constraint that never fires).
    :param num_envs: ``K``, number of episodes tracked side by side.

    ``enforce`` and ``metric`` of the spec are the caller's business: this class decides
    whether the rule fires; the views decide what firing does.
    """

    def __init__(self, spec: ConstraintSpec, num_peers: int, num_envs: int = 1):
        if not isinstance(spec, ConstraintSpec):
            raise TypeError(f"spec must be a ConstraintSpec, got {type(spec).__name__}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        spec.check_peers(num_peers)
        self.spec = spec
        self.num_peers = int(num_peers)
        self.threshold = spec.threshold
        self.start_step = spec.start_step
        self.rule = spec.rule
        self.bound = spec.bound
        self.vote_rule = spec.vote_rule
        self.num_envs = int(num_envs)
        k, m = self.num_envs, self.num_peers
        # Every buffer is allocated once: at K=1 each numpy call costs more than its arithmetic.
        self._count = np.zeros((k, 1))  # steps taken in the episode, a float column to divide by
        self._dist_sum = np.zeros((k, m))
        # Columns 0..m-1: the running uniqueness to each peer; column m: the learner's U, so one set
        # of array ops serves peers and learner.
        self._uniqueness_columns = np.zeros((k, m + 1))
        self._margin = np.empty((k, m + 1))
        self._margin_sum = np.zeros((k, m + 1))
        self._fired = np.zeros((k, m + 1), dtype=bool)
        self._active = np.zeros((k, 1), dtype=bool)
        self._all_past_start = False  # every episode is past the start step: no masking needed
        if isinstance(self.vote_rule, int):
            self._min_votes = self.vote_rule
        elif self.vote_rule == "majority":
            self._min_votes = m // 2 + 1
        elif self.vote_rule == "all":
            self._min_votes = m
        else:
            self._min_votes = None  # "any": decided on U, not by counting votes
        self._terminated = self._fired[:, m] if self._min_votes is None else np.zeros(k, dtype=bool)
        # "average" and "instant" apply from t > tS, "cumulative" from t >= tS.
        self._first_count = self.start_step + (1 if self.rule == "cumulative" else 2)
        # The result is a set of views into the buffers, refreshed by every step.
        self._result = ConstraintStep(self._uniqueness_columns[:, :m], self._uniqueness_columns[:, m], self._fired[:, :m], self._terminated)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start new episodes: all of them, or those where ``mask`` is true."""
        if mask is None:
            mask = slice(None)
        self._count[mask] = 0.0
        self._dist_sum[mask] = 0.0
        self._margin_sum[mask] = 0.0
        self._all_past_start = False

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
        if self._all_past_start:
            active = None
        else:
            active = np.greater_equal(count, self._first_count, out=self._active)
            self._all_past_start = bool(active.all())
        r0, columns, fired = self.threshold, self._uniqueness_columns, self._fired
        if self.rule == "cumulative":
            margin = np.subtract(columns, r0, out=self._margin)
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
                np.less(columns, r0, out=fired)
            if active is not None:
                fired &= active
        if self._min_votes is not None:
            np.greater_equal(result.votes.sum(axis=1), self._min_votes, out=self._terminated)
        return result
