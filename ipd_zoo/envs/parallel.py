"""``SocialInfluenceEnv``: a Gymnasium task as a PettingZoo ``ParallelEnv`` with frozen peers.

The learner drives the task; each peer observes the same state and reports what it would have
done. The environment measures how far the learner's deterministic action is from each peer's,
keeps the running uniqueness, collects the peers' votes and ends the episode when the learner
has been too similar for too long (Interior Policy Differentiation). See
:mod:`ipd_zoo.core.constraint` for the exact rules.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pettingzoo.utils import parallel_to_aec

from ..core.constraint import ConstraintSpec, UniquenessConstraint, VoteRule
from ..peers import ExternalPeer, PeerGroup, as_peer
from .tasks import make_task

__all__ = ["SocialInfluenceEnv", "parallel_env", "env", "LEARNER"]

LEARNER = "learner"


class SocialInfluenceEnv(ParallelEnv):
    """A learner and ``M`` frozen peers on one Gymnasium task.

    =====================  ======================================================================
    argument               meaning
    =====================  ======================================================================
    ``task``               Gymnasium id (``"Hopper-v5"``) or zero-argument factory of a ``gym.Env``
    ``peers``              frozen peers: callables ``(B, obs) -> (B, act)``, torch modules,
                           :class:`~ipd_zoo.peers.FrozenMLP`, or :class:`ExternalPeer`
    ``threshold``          ``r0 >= 0``, the minimal uniqueness
    ``start_step``         ``tS >= 0``, steps before the constraint applies (default 20)
    ``constraint``         ``"cumulative"`` (default), ``"average"`` or ``"instant"``
    ``bound``              ``b > 0`` of the cumulative rule (default 0.1)
    ``metric``             ``"l2"`` (default) or ``"l1"``; Discrete tasks always use D_TV
    ``vote_rule``          ``"any"`` (default), ``"majority"``, ``"all"`` or an integer ``k``
    ``render_mode``        passed to the task (``"rgb_array"``, ...)
    ``**task_kwargs``      passed to ``gymnasium.make``
    =====================  ======================================================================

    Agents are ``["learner", "peer_0", ..., "peer_{M-1}"]``; every agent observes the task
    observation (one shared array) and has the task's action space. The learner's action
    drives the task; a held peer's action is computed by the environment (a supplied one
    overrides it). The learner's *deterministic* action is what gets compared: pass it as
    ``step(actions, deterministic_action=mu)`` or call :meth:`set_deterministic_action` before
    ``step`` (the way through wrappers); without it the executed action is compared.

    Info keys: ``infos["learner"]`` has ``"uniqueness"`` (``U_t``, ``inf`` with no peers),
    ``"constraint_terminated"``, ``"task_terminated"`` and the task's own info;
    ``infos["peer_j"]`` has ``"distance"``, ``"uniqueness"`` and ``"vote"``.
    A constraint termination is a true terminal for every agent; the reward is the task's
    (peers get 0.0); the task's time limit stays a truncation.
    """

    metadata = {
        "name": "social_influence_v0",
        "render_modes": ["rgb_array"],
        "is_parallelizable": True,
        "render_fps": 30,
    }

    def __init__(
        self,
        task: Any,
        peers: Sequence[Any] = (),
        *,
        constraint: ConstraintSpec | str | None = None,
        threshold: float | None = None,
        start_step: int | None = None,
        bound: float | None = None,
        metric: str | None = None,
        vote_rule: VoteRule | None = None,
        enforce: bool | None = None,
        render_mode: str | None = None,
        **task_kwargs: Any,
    ):
        spec = ConstraintSpec.resolve(
            constraint,
            threshold=threshold,
            start_step=start_step,
            bound=bound,
            metric=metric,
            vote_rule=vote_rule,
            enforce=enforce,
        )
        peers = list(peers)
        # Validate the constraint before building anything heavy.
        self._constraint = UniquenessConstraint(spec, len(peers), num_envs=1)
        self.spec = spec
        self.task = make_task(task, render_mode=render_mode, **task_kwargs)
        self.task_id = task if isinstance(task, str) else getattr(self.task.spec, "id", None)
        self.render_mode = self.task.render_mode
        self.metadata = dict(self.metadata)
        task_meta = getattr(self.task, "metadata", {}) or {}
        self.metadata["render_modes"] = list(task_meta.get("render_modes", ["rgb_array"]))
        self.metadata["render_fps"] = task_meta.get("render_fps", 30)

        obs_space = self.task.observation_space
        act_space = self.task.action_space
        if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
            raise ValueError(f"the task's observation space must be a 1-D Box, got {obs_space}")
        if isinstance(act_space, spaces.Box):
            if len(act_space.shape) != 1:
                raise ValueError(f"the task's action space must be a 1-D Box or Discrete, got {act_space}")
            self.discrete = False
            self.act_dim = int(act_space.shape[0])
        elif isinstance(act_space, spaces.Discrete):
            self.discrete = True
            self.act_dim = int(act_space.n)
        else:
            raise ValueError(f"the task's action space must be a 1-D Box or Discrete, got {act_space}")
        self.metric = "tv" if self.discrete else spec.metric
        self.obs_dim = int(obs_space.shape[0])

        self.num_peers = len(peers)
        self.possible_agents = [LEARNER] + [f"peer_{j}" for j in range(self.num_peers)]
        self.peer_agents = self.possible_agents[1:]
        self._obs_spaces = {a: obs_space for a in self.possible_agents}
        self._act_spaces = {a: act_space for a in self.possible_agents}
        self.state_space = obs_space

        self._external = np.array([isinstance(p, ExternalPeer) for p in peers], dtype=bool)
        self._any_external = bool(self._external.any())
        held = [as_peer(p) for p in peers if not isinstance(p, ExternalPeer)]
        self._held_index = np.flatnonzero(~self._external)
        self._peers: PeerGroup | None = None
        self._discrete_peers: list[Any] = []
        if self.discrete:
            for j, peer in zip(self._held_index, held):
                if not hasattr(peer, "action_probabilities"):
                    raise ValueError(
                        f"peer_{j}: on a Discrete task a held peer must provide action_probabilities(obs)"
                    )
            self._discrete_peers = held
        elif held:
            self._peers = PeerGroup(held, self.obs_dim, self.act_dim)
            self._check_peer_outputs()
        self.peers = [peers[j] if self._external[j] else None for j in range(self.num_peers)]
        for j, p in zip(self._held_index, held):
            self.peers[j] = p

        self.agents: list[str] = []
        self._obs: np.ndarray | None = None
        self._pending_deterministic: np.ndarray | None = None
        self._zeros = dict.fromkeys(self.peer_agents, 0.0)
        #: distances ``(M,)`` and :class:`~ipd_zoo.core.constraint.ConstraintStep` of the last step
        self.last_distances: np.ndarray | None = None
        self.last_decision = None

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Space:
        try:
            return self._obs_spaces[agent]
        except KeyError:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}") from None

    def action_space(self, agent: str) -> spaces.Space:
        try:
            return self._act_spaces[agent]
        except KeyError:
            raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}") from None

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, task_info = self.task.reset(seed=seed, options=options)
        self._obs = obs
        self._constraint.reset()
        self._pending_deterministic = None
        self.agents = self.possible_agents[:]
        observations = dict.fromkeys(self.agents, obs)
        infos = {a: {} for a in self.agents}
        infos[LEARNER] = dict(task_info)
        return observations, infos

    def set_deterministic_action(self, action: Any) -> None:
        """Give the learner's deterministic action for the next ``step`` (then forgotten)."""
        self._pending_deterministic = self._check_vector(action, "deterministic action")

    def step(self, actions: Mapping[str, Any], deterministic_action: Any = None):
        if not self.agents:
            raise RuntimeError("the episode is over: call reset() before step()")
        if type(actions) is not dict and not isinstance(actions, Mapping):  # the ABC check is slow
            raise TypeError(f"actions must be a dict keyed by agent name, got {type(actions).__name__}")
        if LEARNER not in actions:
            raise ValueError("actions has no entry for 'learner'")
        if len(actions) > 1:
            self._check_agent_names(actions)
        action = actions[LEARNER]
        learner_action = self._check_learner_action(action)

        if deterministic_action is not None:
            mu = self._check_vector(deterministic_action, "deterministic action")
        elif self._pending_deterministic is not None:
            mu = self._pending_deterministic
        else:
            mu = self._one_hot(learner_action) if self.discrete else learner_action

        distances = None
        if self.num_peers:
            peer_actions = self._peer_actions(actions)  # (M, A) on s_t, before the task moves
            diff = peer_actions - mu
            if self.metric == "l2":
                distances = np.sqrt(np.einsum("ij,ij->i", diff, diff))[None, :]
            else:
                distances = np.abs(diff).sum(axis=1)[None, :]
        # Forgotten only once every check has passed: a refused step changes nothing.
        self._pending_deterministic = None

        obs, reward, task_terminated, truncated, task_info = self.task.step(action)
        self._obs = obs

        if distances is not None:
            decided = self._constraint.step(distances)
            self.last_distances = distances[0]
            self.last_decision = decided  # views, refreshed by the next step
            fired = bool(decided.terminated[0])
            uniqueness = float(decided.uniqueness[0])
        else:
            self._constraint.step(None)
            fired = False
            uniqueness = math.inf
        terminated = bool(task_terminated) or fired
        truncated = bool(truncated)

        agents = self.agents
        observations = dict.fromkeys(agents, obs)
        rewards = dict(self._zeros)
        rewards[LEARNER] = float(reward)
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        learner_info = dict(task_info)
        learner_info["uniqueness"] = uniqueness
        learner_info["constraint_terminated"] = fired
        learner_info["task_terminated"] = bool(task_terminated)
        infos = {LEARNER: learner_info}
        if distances is not None:
            for name, d, u, v in zip(
                self.peer_agents,
                distances[0].tolist(),
                decided.peer_uniqueness[0].tolist(),
                decided.votes[0].tolist(),
            ):
                infos[name] = {"distance": d, "uniqueness": u, "vote": v}
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    # ------------------------------------------------------------------ extras
    def state(self) -> np.ndarray:
        if self._obs is None:
            raise RuntimeError("call reset() before state()")
        return np.array(self._obs, copy=True)

    def render(self):
        return self.task.render()

    def close(self) -> None:
        self.task.close()

    @property
    def unwrapped(self) -> "SocialInfluenceEnv":
        return self

    # ------------------------------------------------------------------ helpers
    def _peer_actions(self, actions: Mapping[str, Any]) -> np.ndarray:
        obs = self._obs[None, :]
        if self.discrete:
            out = np.empty((self.num_peers, self.act_dim))
            for j, peer in zip(self._held_index, self._discrete_peers):
                out[j] = self._check_probabilities(peer.action_probabilities(obs)[0], f"peer_{j}")
        elif self._peers is not None:
            computed = self._peers(obs)[:, 0, :]
            if len(self._held_index) == self.num_peers:
                out = computed
            else:
                out = np.empty((self.num_peers, self.act_dim))
                out[self._held_index] = computed
        else:
            out = np.empty((self.num_peers, self.act_dim))
        if len(actions) > 1 or self._any_external:
            for j, agent in enumerate(self.peer_agents):  # only when the caller supplies peer actions
                if agent in actions:
                    out[j] = self._supplied_peer_action(actions[agent], agent)
                elif self._external[j]:
                    raise ValueError(f"{agent} is an ExternalPeer: its action must be supplied in actions")
        return out

    def _supplied_peer_action(self, action: Any, agent: str) -> np.ndarray:
        if self.discrete:
            array = np.asarray(action)
            if array.ndim == 0:
                self._check_learner_action(action, agent)
                return self._one_hot(int(array))
            return self._check_probabilities(array, agent)
        return self._check_vector(action, f"{agent}'s action")

    def _check_agent_names(self, actions: Mapping[str, Any]) -> None:
        unknown = [a for a in actions if a not in self._obs_spaces]
        if unknown:
            raise ValueError(f"unknown agent(s) {unknown}; agents are {self.possible_agents}")

    def _check_learner_action(self, action: Any, agent: str = LEARNER) -> np.ndarray:
        if self.discrete:
            array = np.asarray(action)
            if array.shape != () or not np.issubdtype(array.dtype, np.integer):
                raise ValueError(f"{agent}'s action must be an integer, got {action!r}")
            if not 0 <= int(array) < self.act_dim:
                raise ValueError(f"{agent}'s action {int(array)} is outside Discrete({self.act_dim})")
            return array
        return self._check_vector(action, f"{agent}'s action")

    def _check_vector(self, action: Any, what: str) -> np.ndarray:
        array = np.asarray(action)
        if array.shape != (self.act_dim,):
            raise ValueError(f"{what} has shape {array.shape}, expected ({self.act_dim},)")
        if array.dtype.kind not in "fiu":
            raise TypeError(f"{what} must be numeric, got dtype {array.dtype}")
        # One reduction instead of isfinite + all; the sum is only non-finite if an entry is
        # (or on overflow, which the exact check below then clears).
        if not math.isfinite(np.add.reduce(array, axis=None)) and not np.isfinite(array).all():
            raise ValueError(f"{what} contains NaN or infinite values: {array}")
        return array

    def _check_probabilities(self, probs: Any, what: str) -> np.ndarray:
        array = self._check_vector(probs, f"{what} probabilities").astype(np.float64)
        if (array < 0).any() or abs(array.sum() - 1.0) > 1e-5:
            raise ValueError(f"{what} probabilities must be non-negative and sum to 1, got {array}")
        return array

    def _one_hot(self, action: Any) -> np.ndarray:
        out = np.zeros(self.act_dim)
        out[int(action)] = 1.0
        return out

    def _check_peer_outputs(self) -> None:
        probe = np.zeros((2, self.obs_dim))
        try:
            out = self._peers(probe)
        except (ValueError, TypeError):
            raise
        except Exception as exc:
            raise ValueError(f"a peer failed on observations of shape {probe.shape}: {exc}") from exc
        if out.shape != (len(self._peers), 2, self.act_dim):
            raise ValueError(f"peers gave actions of shape {out.shape[1:]}, expected (2, {self.act_dim})")


def parallel_env(task: Any, peers: Sequence[Any] = (), **kwargs: Any) -> SocialInfluenceEnv:
    """Make a :class:`SocialInfluenceEnv` (arguments documented there)."""
    return SocialInfluenceEnv(task, peers, **kwargs)


def env(task: Any, peers: Sequence[Any] = (), **kwargs: Any):
    """The AEC version of :func:`parallel_env` (through ``pettingzoo.utils.parallel_to_aec``)."""
    return parallel_to_aec(parallel_env(task, peers, **kwargs))
