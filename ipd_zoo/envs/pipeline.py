"""The one step pipeline every view calls: peer actions -> distances -> constraint -> result.

Every view (the PettingZoo ParallelEnv and AEC env, the learner-only and single-agent views,
the batched vector env) owns one :class:`StepPipeline` for its ``K`` episodes (``K = 1``
except in the vector env) and packs the :class:`StepResult` into its own infos
(:mod:`ipd_zoo.envs.infos`). So distances, votes, ``enforce``, Discrete tasks, caller-run
peers and the learner's deterministic action behave the same everywhere.

Which of the learner's actions it is given to compare is decided by
:class:`~ipd_zoo.envs.learner_action.LearnerActionSource`. With a metric of kind
``"gaussian"`` (``w2``) the learner's compared action is its Gaussian, ``[mean, std]``
(:attr:`StepPipeline.compare_dim` wide), and each held peer's std is read once here. Under the ``"state"``
metric the peers' state samples give the distances (:mod:`ipd_zoo.envs.state_scorer`) and no
peer policy is called; the learner's action plays no part.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from gymnasium import spaces

from ..core.constraint import ConstraintSpec, UniquenessConstraint
from ..core.gaussian import policy_gaussian
from ..core.metrics import Metric, PipelineFn, get_metric
from ..peers import ExternalPeer, PeerGroup, state_sample_of
from ..peers.gaussian import peer_action_std
from .checks import check_probabilities

__all__ = [
    "StepPipeline",
    "StepResult",
    "check_action_space",
    "pipeline_distances",
    "resolve_peers",
    "uniqueness_to_peers",
]

def check_action_space(space: spaces.Space) -> tuple[bool, int]:
    """``(discrete, act_dim)`` of a 1-D Box or Discrete action space; anything else raises."""
    if isinstance(space, spaces.Box) and len(space.shape) == 1:
        return False, int(space.shape[0])
    if isinstance(space, spaces.Discrete):
        return True, int(space.n)
    raise ValueError(f"the task's action space must be a 1-D Box or Discrete, got {space}")


@dataclass
class StepResult:
    """What the peers and the constraint made of one step, for ``K`` episodes and ``M`` peers.

    The arrays may be views into the pipeline's buffers, valid until its next step: copy
    what you keep.
    """

    #: ``(M, K, A)`` each peer's action on ``s_t`` (probabilities if Discrete); ``None`` under the
    #: state metric, which calls no peer policy
    peer_actions: np.ndarray | None
    distances: np.ndarray  #: ``(K, M)`` ``d_j,t``
    peer_uniqueness: np.ndarray  #: ``(K, M)`` ``u_j,t``
    uniqueness: np.ndarray  #: ``(K,)`` ``U_t`` (``inf`` with no peers)
    votes: np.ndarray  #: ``(K, M)`` bool, each peer's vote
    violated: np.ndarray  #: ``(K,)`` bool, the rule fired
    terminated: np.ndarray  #: ``(K,)`` bool, the constraint ends the episode (``violated`` if enforced)


class StepPipeline:
    """Peers, distances and the constraint for ``num_envs`` episodes of one task.

    :param peers: held peers (anything :func:`~ipd_zoo.peers.as_peer` accepts; on Discrete
        tasks objects with ``action_probabilities(obs)``) and :class:`~ipd_zoo.peers.ExternalPeer`.
    :param spec: the constraint's settings.
    :param obs_dim: the task's observation size.
    :param action_space: the task's (single-copy) action space, 1-D Box or Discrete.
    :param num_envs: ``K``.
    """

    def __init__(
        self,
        peers: Sequence[Any],
        spec: ConstraintSpec,
        *,
        obs_dim: int,
        action_space: spaces.Space,
        num_envs: int = 1,
    ):
        peers = list(peers)
        self.spec = spec
        self.constraint = UniquenessConstraint(spec, len(peers), num_envs=num_envs)
        self.discrete, self.act_dim = check_action_space(action_space)
        by_state = get_metric(spec.metric).kind == "state"
        self.metric = "tv" if self.discrete and not by_state else spec.metric
        record = get_metric(self.metric)
        #: resolved once here, so the per-step path makes no lookup (envs keep it if the registry changes)
        self._distances = None if by_state else pipeline_distances(record)
        #: the metric compares Gaussian policies: the learner's compared action is ``[mean, std]``
        self.gaussian = record.kind == "gaussian"
        #: the width of the learner's compared action: ``A``, or ``2 A`` for a Gaussian metric
        self.compare_dim = 2 * self.act_dim if self.gaussian else self.act_dim
        self.obs_dim = int(obs_dim)
        self.num_envs = int(num_envs)
        self.num_peers = len(peers)
        #: the "state" metric's distances: the peers' state samples stand in for their policies
        self._scorer = state_scorer(peers, self.obs_dim, spec.metric) if by_state and peers else None
        self.external = np.array([isinstance(p, ExternalPeer) for p in peers], dtype=bool)
        if self.gaussian and self.external.any():
            raise ValueError(
                f"peer_{int(np.flatnonzero(self.external)[0])} is an ExternalPeer: metric {self.metric!r} needs "
                "each peer's action std, which the env reads from the peers it holds"
            )
        self.any_external = bool(self.external.any())
        self.held_index = np.flatnonzero(~self.external)
        held = [p for p in peers if not isinstance(p, ExternalPeer)]
        self._group: PeerGroup | None = None
        self._discrete_peers: list[Any] = []
        if by_state:
            pass  # no peer policy is ever called
        elif self.discrete:
            for j, peer in zip(self.held_index, held):
                if not hasattr(peer, "action_probabilities"):
                    raise ValueError(f"peer_{j}: on a Discrete task a held peer must provide action_probabilities(obs)")
            self._discrete_peers = held
        elif held:
            self._group = PeerGroup(held, self.obs_dim, self.act_dim)
            self._check_peer_outputs()
        #: the peers as given, held ones converted (``None`` never appears)
        self.peers = [p if isinstance(p, ExternalPeer) else None for p in peers]
        converted = self._group.peers if self._group is not None else held
        for j, p in zip(self.held_index, converted):
            self.peers[j] = p
        if self.gaussian and converted:  # std is state-independent: read and checked once
            stds = np.stack([peer_action_std(p, f"peer_{j}", self.act_dim) for j, p in zip(self.held_index, converted)])
            self._distances = _GaussianDistances(self._distances, stds)
        k, m = self.num_envs, self.num_peers
        self._all_held_box = self._group is not None and len(self.held_index) == m
        #: every peer in one group: the per-step path calls its evaluation directly
        self._forward = self._group.evaluate if self._all_held_box else None
        self._enforce = bool(spec.enforce)
        self._actions = np.zeros((m, k, self.act_dim))
        self._no_terminations = np.zeros(k, dtype=bool)
        self._no_peers = StepResult(
            np.zeros((0, k, self.act_dim)),
            np.zeros((k, 0)),
            np.zeros((k, 0)),
            np.full(k, math.inf),
            np.zeros((k, 0), dtype=bool),
            self._no_terminations,
            self._no_terminations,
        )

    @property
    def action_peers(self) -> int:
        """How many peers compare the learner's deterministic action (0 under the state metric,
        which needs none: the views then do not ask for one)."""
        return 0 if self._distances is None else self.num_peers

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start new episodes: all of them, or those where ``mask`` is true."""
        self.constraint.reset(mask)

    def peer_actions(self, obs: np.ndarray, supplied: Mapping[int, np.ndarray] | None = None) -> np.ndarray | None:
        """``(M, K, A)`` actions of every peer on ``obs`` ``(K, obs_dim)``; ``None`` under the state
        metric (no peer policy is called, and the infos then carry no peer action).

        :param supplied: actions ``(K, A)`` of the :class:`~ipd_zoo.peers.ExternalPeer` peers,
            by peer index (already checked by the view); required for each of them.
        """
        if self._all_held_box:
            return self._group(obs)
        out = self._actions
        if self._scorer is not None:
            return None
        if self._group is not None:
            out[self.held_index] = self._group(obs)
        for j, peer in zip(self.held_index, self._discrete_peers):
            out[j] = check_probabilities(peer.action_probabilities(obs), (self.num_envs, self.act_dim), f"peer_{j}")
        if self.any_external:
            for j in np.flatnonzero(self.external):
                if supplied is None or j not in supplied:
                    raise ValueError(f"peer_{j} is an ExternalPeer: its action must be supplied")
                out[j] = supplied[j]
        return out

    def step(
        self, obs: np.ndarray, mu: np.ndarray, supplied: Mapping[int, np.ndarray] | None = None
    ) -> StepResult:
        """Measure ``mu`` ``(K, A)`` (the learner's deterministic actions on ``obs``) and decide.

        Call it before the task moves: ``obs`` is ``s_t``, the observation ``mu`` answers.
        Views that step the task in between call :meth:`measure` and :meth:`decide` instead.
        """
        return self.decide(self.measure(obs, mu, supplied))

    def measure(
        self, obs: np.ndarray, mu: np.ndarray, supplied: Mapping[int, np.ndarray] | None = None
    ) -> tuple[np.ndarray | None, np.ndarray] | None:
        """The peers' actions ``(M, K, A)`` on ``obs`` (``None`` under the state metric) and their
        distances ``(K, M)`` to ``mu``.

        Changes no state, so a view can measure, step the task, and only then :meth:`decide`:
        a step refused here (a peer that fails or gives non-finite actions, a distance that
        overflows) or by the task leaves the episode's statistics as they were.

        :returns: ``None`` when there are no peers.
        :raises ValueError: naming the peer whose action or distance is not finite.
        """
        if not self.num_peers:
            return None
        if self._scorer is not None:
            return None, self._scorer(obs)  # finite: the scorer refuses non-finite states
        forward = self._forward
        actions = forward(obs) if forward is not None else self.peer_actions(obs, supplied)  # (M, K, A)
        distances = self._distances(actions, mu)  # (K, M)
        # A NaN or infinite peer action, or one so large that its distance overflows, would
        # make U_t NaN or inf for the rest of the episode, silently: refuse it instead.
        if np.count_nonzero(np.isfinite(distances)) != distances.size:
            _raise_not_finite(actions, distances, self.metric)
        return actions, distances

    def mean_distances(
        self, obs: np.ndarray, mu: np.ndarray, supplied: Mapping[int, np.ndarray] | None = None
    ) -> np.ndarray:
        """``(M,)`` ``D^rho`` to each peer: the mean distance over the ``K`` rows of ``obs``, a
        batch of states drawn from rho (``num_envs`` is the batch size). Changes no state.

        :param obs: ``(K, obs_dim)`` states.
        :param mu: ``(K, A)`` the learner's deterministic actions on them.
        """
        measured = self.measure(obs, mu, supplied)
        return np.zeros(0) if measured is None else measured[1].mean(axis=0)

    def decide(self, measured: tuple[np.ndarray | None, np.ndarray] | None) -> StepResult:
        """Account for what :meth:`measure` returned and decide termination (the state changes here)."""
        if measured is None:
            self.constraint.step(None)
            return self._no_peers
        actions, distances = measured
        decided = self.constraint.step(distances)
        terminated = decided.terminated if self._enforce else self._no_terminations
        return StepResult(
            actions,
            distances,
            decided.peer_uniqueness,
            decided.uniqueness,
            decided.votes,
            decided.terminated,
            terminated,
        )

    def _check_peer_outputs(self) -> None:
        probe = np.zeros((2, self.obs_dim))
        try:
            out = self._group(probe)
        except (ValueError, TypeError):
            raise
        except Exception as exc:
            raise ValueError(f"a peer failed on observations of shape {probe.shape}: {exc}") from exc
        if out.shape != (len(self._group), 2, self.act_dim):
            raise ValueError(f"peers gave actions of shape {out.shape[1:]}, expected (2, {self.act_dim})")


def uniqueness_to_peers(policy: Callable[[np.ndarray], Any], peers: Sequence[Any], states: np.ndarray,
                        spec: ConstraintSpec) -> float:
    """``U = min_j D^rho(policy, peer_j)`` on ``states`` of a Box task, measured as the envs
    measure it: the same :class:`StepPipeline`, so the spec's metric (``inf`` without peers).

    :param policy: maps states ``(N, obs_dim)`` to deterministic actions ``(N, A)``; for a
        ``"gaussian"`` metric (``w2``) these are its means and it has an ``action_std``.
    :param peers: held peers (what the envs accept).
    :param states: ``(N, obs_dim)`` states drawn from rho, e.g. the policy's own evaluation visits.
    :param spec: the constraint whose ``metric`` is used.
    """
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2 or states.shape[0] == 0:
        raise ValueError(f"states must be a non-empty (N, obs_dim) batch, got shape {states.shape}")
    if not len(peers):
        return math.inf
    if get_metric(spec.metric).kind == "gaussian":
        mu = policy_gaussian(policy, states, "the policy")
        act_dim = mu.shape[-1] // 2
    else:
        mu = np.asarray(policy(states), dtype=np.float64)
        act_dim = mu.shape[-1]
    box = spaces.Box(-np.inf, np.inf, shape=(act_dim,), dtype=np.float64)
    spec = spec.replace(vote_rule="any")  # votes play no part in U; k may exceed these peers
    pipeline = StepPipeline(peers, spec, obs_dim=states.shape[1], action_space=box, num_envs=len(states))
    return float(pipeline.mean_distances(states, mu).min())


def state_scorer(peers: Sequence[Any], obs_dim: int, metric: str = "state") -> Any:
    """The :class:`~ipd_zoo.envs.state_scorer.StateScorer` of the peers' state samples.

    :param peers: every peer; each must carry a :class:`~ipd_zoo.peers.StateSample` (or be one).
    :param obs_dim: the task's observation size.
    :param metric: the state metric (``state`` or ``state-kernel``), which picks the scorer's form.
    :raises ValueError: naming the first peer that carries none.
    """
    samples = []
    for j, peer in enumerate(peers):
        sample = state_sample_of(peer)
        if sample is None:
            what = "an ExternalPeer" if isinstance(peer, ExternalPeer) else type(peer).__name__
            raise ValueError(
                f"peer_{j} ({what}) carries no state sample: metric {metric!r} needs peers that carry the states "
                "they visited (members frozen with a sample, or an ipd_zoo.StateSample)"
            )
        samples.append(sample)
    from .state_scorer import STATE_FORMS, StateScorer  # imported only when a state metric is used

    return StateScorer(samples, obs_dim, STATE_FORMS[metric])


def pipeline_distances(metric: Metric) -> PipelineFn:
    """The function the pipeline calls each step: peer actions ``(M, K, A)`` and the learner's
    ``(K, A)`` to distances ``(K, M)``; the built-ins' fast path, else the metric's own ``fn``."""
    return metric.fast if metric.fast is not None else _AddedMetric(metric)


class _AddedMetric:
    """A registered metric's ``fn`` in the pipeline's layout, its output's shape checked."""

    def __init__(self, metric: Metric):
        self.name, self.fn = metric.name, metric.fn

    def __call__(self, actions: np.ndarray, mu: np.ndarray) -> np.ndarray:
        out = np.asarray(self.fn(actions, np.broadcast_to(mu, actions.shape)), dtype=np.float64)
        if out.shape != actions.shape[:2]:
            raise ValueError(
                f"metric {self.name!r} gave distances of shape {out.shape} for peer actions of shape "
                f"{actions.shape}; expected {actions.shape[:2]}"
            )
        return out.T


class _GaussianDistances:
    """A Gaussian metric in the pipeline's layout: the peers' means ``(M, K, A)`` joined with
    their stds into ``[mean, std]`` rows, compared with the learner's ``(K, 2 A)``."""

    def __init__(self, distances: PipelineFn, stds: np.ndarray):
        self.distances = distances
        self.stds = stds[:, None, :]  # (M, 1, A)
        self.act_dim = stds.shape[1]
        self._rows = np.empty((stds.shape[0], 0, 2 * self.act_dim))

    def __call__(self, means: np.ndarray, mu: np.ndarray) -> np.ndarray:
        rows = self._rows
        if rows.shape[1] != means.shape[1]:  # K changes only between callers (a batch of states)
            rows = self._rows = np.empty((means.shape[0], means.shape[1], 2 * self.act_dim))
            rows[:, :, self.act_dim :] = self.stds
        rows[:, :, : self.act_dim] = means
        return self.distances(rows, mu)


def _raise_not_finite(actions: np.ndarray, distances: np.ndarray, metric: str) -> None:
    """Raise a ``ValueError`` naming the first peer whose action or distance is not finite."""
    bad = ~np.isfinite(distances)  # (K, M)
    j = int(np.flatnonzero(bad.any(axis=0))[0])
    k = int(np.flatnonzero(bad[:, j])[0])
    action = actions[j, k]
    if not np.isfinite(action).all():
        raise ValueError(f"peer_{j} returned NaN or infinite actions: {action}")
    if np.isnan(distances[k, j]):  # finite actions: only an added metric's fn gives NaN
        raise ValueError(f"metric {metric!r} gave a NaN distance between peer_{j}'s action {action} and the learner's")
    raise ValueError(
        f"peer_{j}'s distance to the learner overflowed to {distances[k, j]} (its action {action} is too "
        "large to compare): a peer must return actions on the task's scale"
    )


def resolve_peers(peers: Any, task_id: str | None) -> list[Any]:
    """The peer list from ``peers=``: a sequence, or a population-store path whose members become peers."""
    if isinstance(peers, (str, os.PathLike)):
        from ..store import Population

        store = Population(peers, create=False)
        if task_id is not None and store.task is not None and store.task != task_id:
            raise ValueError(f"the population store {os.fspath(peers)!r} holds peers for {store.task}, not {task_id}")
        return list(store.peers())
    if isinstance(peers, (np.ndarray, dict)) or not hasattr(peers, "__iter__"):
        raise TypeError(f"peers must be a sequence of policies or a population-store path, got {type(peers).__name__}")
    return list(peers)
