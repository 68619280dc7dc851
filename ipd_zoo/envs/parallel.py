"""``SocialInfluenceEnv``: a Gymnasium task as a PettingZoo ``ParallelEnv`` with frozen peers.

The learner drives the task; each peer observes the same state and reports what it would have
done. The environment measures how far the learner's deterministic action is from each peer's,
keeps the running uniqueness, collects the peers' votes and ends the episode when the learner
has been too similar for too long (Interior Policy Differentiation). The exact rules are in
:mod:`ipd_zoo.core.constraint`; the per-step work is :class:`~ipd_zoo.envs.pipeline.StepPipeline`,
shared with every other view.
"""

from __future__ import annotations

import os
import warnings
from typing import Any, Callable, Mapping, Sequence

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ..core.constraint import ConstraintSpec
from ..peers import ExternalPeer
from . import infos as info_dicts
from .fast_task import fast_task
from .checks import check_box_action, check_discrete_action, check_probabilities, one_hot, resolve_spec
from .learner_action import LearnerActionSource
from .pipeline import StepPipeline, check_action_space, resolve_peers
from ..tasks import make_task
from .infos import probe_step_info

__all__ = ["SocialInfluenceEnv", "parallel_env", "paired_action_space", "LEARNER"]

LEARNER = "learner"
_LEARNER_ACTION = f"{LEARNER}'s action"  # the checks' label, built once rather than per step


class SocialInfluenceEnv(ParallelEnv):
    """A learner and ``M`` frozen peers on one Gymnasium task.

    =======================  ====================================================================
    argument                 meaning
    =======================  ====================================================================
    ``task``                 Gymnasium id (``"Hopper-v5"``) or zero-argument factory of a ``gym.Env``
    ``peers``                frozen peers: callables ``(B, obs) -> (B, act)``, torch modules,
                             :class:`~ipd_zoo.peers.FrozenMLP`, :class:`~ipd_zoo.peers.ExternalPeer`,
                             or the path of a population store (its members become the peers)
    ``constraint``           a :class:`~ipd_zoo.core.constraint.ConstraintSpec`: ``threshold``
                             (r0), ``start_step`` (tS, default 20), ``rule`` (``"cumulative"``,
                             ``"average"``, ``"instant"``), ``bound``, ``vote_rule``, ``metric``
                             (Discrete tasks always use D_TV) and ``enforce`` (``False`` only
                             measures: the reward-shaping methods)
    ``threshold``            ``r0 >= 0`` alone, short for ``constraint=ConstraintSpec(threshold=r0)``;
                             one of the two is required when there are peers, not both
    ``peers_as_agents``      ``True`` (default): peers are agents ``peer_j``; ``False``: the only
                             agent is the learner and the peers' figures are in
                             ``infos["learner"]["peers"]`` (for libraries that train every agent)
    ``learner_policy``       ``fn(obs) -> deterministic action`` the env calls on ``s_t``, or
                             ``"executed"`` to compare the executed action on purpose
    ``paired_action``        ``True``: the learner's action carries its deterministic action with
                             it, ``[executed, deterministic]``, in a Box twice the task's width
                             (see :func:`paired_action_space`); the first half steps the task, the
                             second is compared with the peers. For libraries whose envs run in
                             other processes, where no ``learner_policy`` can follow the weights.
                             With ``metric="w2"``: ``[executed, mean, std]``, three times as wide
    ``max_cycles``           episode limit in learner steps (a truncation), on top of the task's own
    ``render_mode``          passed to the task (``"rgb_array"``, ``"depth_array"``, ``"human"``);
                             ``"human"`` with no display warns and opens no window
    ``**task_kwargs``        passed to ``gymnasium.make``
    =======================  ====================================================================

    Agents are ``["learner", "peer_0", ..., "peer_{M-1}"]``; every agent observes the task
    observation and has the task's action space. The learner's action drives the task. A held
    peer's action is always the env's own: an entry for it in ``actions`` (any value, ``None``
    included) is accepted and ignored; only :class:`~ipd_zoo.peers.ExternalPeer` peers take the
    supplied action. The learner's *deterministic* action is what gets compared, found in this
    order: ``step(actions, deterministic_action=mu)``, :meth:`set_deterministic_action`,
    ``learner_policy`` (see :meth:`set_learner_policy`), else the executed action with a
    one-time warning. With ``metric="w2"`` (Wasserstein-2 between Gaussian policies) what is
    compared is the learner's ``[mean, std]`` (``2 A`` numbers, std > 0) through the same
    channels, and every held peer needs an ``action_std``; the executed action is never used.

    Info keys are listed in :mod:`ipd_zoo.envs.infos`; reset infos have the same keys as step
    infos. A constraint termination is a true terminal for every agent; the reward is the
    task's (peers get 0.0); time limits (the task's and ``max_cycles``) stay truncations.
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
        peers: Sequence[Any] | str | os.PathLike = (),
        *,
        constraint: ConstraintSpec | None = None,
        threshold: float | None = None,
        peers_as_agents: bool = True,
        learner_policy: Callable[[np.ndarray], Any] | str | None = None,
        paired_action: bool = False,
        max_cycles: int | None = None,
        render_mode: str | None = None,
        **task_kwargs: Any,
    ):
        ConstraintSpec.refuse_loose_settings(task_kwargs, threshold)  # not the task's: say where they go
        spec = resolve_spec(peers, constraint, threshold)
        _check_max_cycles(max_cycles)
        task_render_mode = _task_render_mode(render_mode)
        peers = resolve_peers(peers, task if isinstance(task, str) else None)
        if not peers_as_agents and any(isinstance(p, ExternalPeer) for p in peers):
            raise ValueError("peers_as_agents=False needs every peer held by the env (no ExternalPeer)")
        spec.check_peers(len(peers))  # before building anything heavy
        self.spec = spec
        # The task's own step, without its Python layers where that is exact (fast_task.py).
        self.task = fast_task(make_task(task, render_mode=task_render_mode, **task_kwargs))
        self.task_id = task if isinstance(task, str) else getattr(self.task.spec, "id", None)
        # "human" without a display is kept as asked (no window, render() gives None)
        self.render_mode = render_mode if render_mode == "human" else self.task.render_mode
        self.metadata = _metadata(self.task)

        obs_space, act_space = self.task.observation_space, self.task.action_space
        if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
            raise ValueError(f"the task's observation space must be a 1-D Box, got {obs_space}")
        self.discrete, self.act_dim = check_action_space(act_space)
        self.obs_dim = int(obs_space.shape[0])
        self._pipeline = StepPipeline(peers, spec, obs_dim=self.obs_dim, action_space=act_space)
        self.metric = self._pipeline.metric
        self.num_peers = len(peers)
        self.peers = self._pipeline.peers
        self.peers_as_agents = bool(peers_as_agents)
        self.max_cycles = None if max_cycles is None else int(max_cycles)
        if paired_action and self.discrete:
            raise ValueError("paired_action=True needs a Box action space (a Discrete task's deterministic action is its probabilities)")
        self._learner_action = LearnerActionSource(
            learner_policy,
            self._pipeline.action_peers,  # 0 under the state metric: no deterministic action needed
            discrete=self.discrete,
            shape=(self._pipeline.compare_dim,),
            batched=False,
            paired=bool(paired_action),
            executed_as_index=True,
            gaussian=self._pipeline.gaussian,
        )
        gaussian = self._pipeline.gaussian
        self._declare_agents(obs_space, paired_action_space(act_space, gaussian=gaussian) if paired_action else act_space)
        self._step_keys, self._widen = probe_step_info(self.task)
        self._act_shape = (self.act_dim,)
        #: the learner's action shape in paired mode, ``(2 A,)`` (``(3 A,)`` with w2); ``None`` otherwise
        self._paired = ((3 if gaussian else 2) * self.act_dim,) if paired_action else None
        self.agents: list[str] = []
        #: ``s_t`` as a ``(1, obs_dim)`` row, our own copy (the peers take batches)
        self._obs_row: np.ndarray | None = None
        self._t = 0

    def _declare_agents(self, obs_space: spaces.Space, learner_space: spaces.Space) -> None:
        """Agent names and their spaces, one cached object each (PettingZoo checks identity)."""
        self.peer_agents = [f"peer_{j}" for j in range(self.num_peers)]
        self.possible_agents = [LEARNER] + (self.peer_agents if self.peers_as_agents else [])
        self._obs_spaces = {a: obs_space for a in self.possible_agents}
        self._act_spaces = {a: self.task.action_space for a in self.possible_agents}
        self._act_spaces[LEARNER] = learner_space  # the task's, or in paired mode twice as wide
        self._known = set(self._obs_spaces) | set(self.peer_agents)
        self._external_names = {self.peer_agents[j]: j for j in np.flatnonzero(self._pipeline.external)}
        self.state_space = obs_space
        self._zeros = dict.fromkeys(self.possible_agents[1:], 0.0)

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

    # ------------------------------------------------------------------ the learner's action
    def set_deterministic_action(self, action: Any) -> None:
        """Give the learner's deterministic action for the next ``step`` (then forgotten)."""
        self._learner_action.set_pending(action)

    def set_learner_policy(self, policy: Callable[[np.ndarray], Any] | str | None) -> None:
        """``policy(obs) -> deterministic action``, called by the env on ``s_t`` at every step
        (``"executed"``: compare the executed action on purpose; ``None``: no policy)."""
        self._learner_action.set_policy(policy)

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, task_info = self.task.reset(seed=seed, options=options)
        self._obs_row = np.array(obs, copy=True, ndmin=2)  # ours: a caller editing what we return changes nothing
        self._pipeline.reset()
        self._learner_action.pending = None
        self._t = 0
        self.agents = self.possible_agents[:]
        observations = dict.fromkeys(self.agents, obs)
        learner = info_dicts.reset_learner_info(task_info, self._step_keys, self._widen)
        supplied = {j: np.full((1, self.act_dim), np.nan) for j in self._external_names.values()}
        peer_actions = self._pipeline.peer_actions(self._obs_row, supplied)
        if peer_actions is not None:
            peer_actions = peer_actions[:, 0]
        if self.peers_as_agents:
            infos = info_dicts.reset_peer_infos(self.peer_agents, peer_actions)
        else:
            learner["peers"] = info_dicts.reset_peers_summary(self.num_peers, peer_actions)
            infos = {}
        infos[LEARNER] = learner
        return observations, infos

    def step(self, actions: Mapping[str, Any], deterministic_action: Any = None):
        if not self.agents:
            raise RuntimeError("the episode is over: call reset() before step()")
        if type(actions) is not dict and not isinstance(actions, Mapping):  # the ABC check is slow
            raise TypeError(f"actions must be a dict keyed by agent name, got {type(actions).__name__}")
        if LEARNER not in actions:
            raise ValueError("actions has no entry for 'learner'")
        action = actions[LEARNER]
        source = self._learner_action
        if self.discrete:
            executed = self._check_learner_action(action)
        elif self._paired is None:  # the Box check inline: this runs every step
            executed = check_box_action(action, self._act_shape, _LEARNER_ACTION)
        else:  # paired_action: [executed, deterministic], checked as one array, then split
            executed, mu = source.split_paired(check_box_action(action, self._paired, _LEARNER_ACTION), deterministic_action)
        row = self._obs_row
        if self._paired is None:
            mu = source.compare(executed, row[0], deterministic_action)
        supplied = self._supplied_peer_actions(actions) if len(actions) > 1 or self._external_names else None
        pipeline = self._pipeline
        measured = pipeline.measure(row, mu, supplied)  # may refuse the step; changes nothing
        # The checked array steps the task (not what the caller passed: a torch tensor or a
        # list would reach the task unconverted), and the constraint counts the step only
        # once the task has taken it, so a refused step leaves no trace.
        next_obs, reward, task_terminated, truncated, task_info = self.task.step(
            executed[()] if self.discrete else executed
        )
        result = pipeline.decide(measured)
        source.pending = None  # forgotten only once the step has happened
        self._obs_row = np.array(next_obs, copy=True, ndmin=2)
        self._t += 1
        task_terminated = bool(task_terminated)
        terminated = task_terminated or result.terminated.item(0)
        truncated = bool(truncated) or (self.max_cycles is not None and self._t >= self.max_cycles)
        return self._pack(next_obs, float(reward), terminated, truncated, task_info, task_terminated, result)

    def _pack(self, obs, reward, terminated, truncated, task_info, task_terminated, result):
        agents = self.agents
        observations = dict.fromkeys(agents, obs)
        rewards = dict(self._zeros)
        rewards[LEARNER] = reward
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        learner = info_dicts.learner_info(task_info, result, 0, task_terminated, self._widen)
        if self.peers_as_agents:
            infos = info_dicts.peer_infos(self.peer_agents, result, 0) if self.num_peers else {}
        else:
            learner["peers"] = info_dicts.peers_summary(result, 0)
            infos = {}
        infos[LEARNER] = learner
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    # ------------------------------------------------------------------ extras
    def state(self) -> np.ndarray:
        if self._obs_row is None:
            raise RuntimeError("call reset() before state()")
        return self._obs_row[0].copy()

    def render(self, *args: Any, **kwargs: Any):
        """The task's frame (PettingZoo and RLlib callers may pass a mode; the env's own is used).

        Without a ``render_mode`` there is nothing to draw: a warning and ``None``, as
        PettingZoo's own environments do."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() was called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self.task.render_mode is None:  # "human" with no display: no window to draw in
            return None
        return self.task.render()

    def close(self) -> None:
        self.task.close()

    @property
    def unwrapped(self) -> "SocialInfluenceEnv":
        return self

    # ------------------------------------------------------------------ checks
    def _supplied_peer_actions(self, actions: Mapping[str, Any]) -> dict[int, np.ndarray]:
        unknown = [a for a in actions if a not in self._known]
        if unknown:
            raise ValueError(f"unknown agent(s) {unknown}; agents are {self.possible_agents}")
        supplied = {}
        for name, j in self._external_names.items():
            if name not in actions or actions[name] is None:
                raise ValueError(f"{name} is an ExternalPeer: its action must be supplied in actions")
            supplied[j] = self._external_action(actions[name], name)[None]
        return supplied  # held peers' entries are ignored: their actions are the env's

    def _external_action(self, action: Any, agent: str) -> np.ndarray:
        if self.discrete:
            if np.ndim(action) == 0:
                return one_hot(self._check_learner_action(action, agent), self.act_dim)
            return check_probabilities(action, (self.act_dim,), agent)
        return check_box_action(action, (self.act_dim,), f"{agent}'s action")

    def _check_learner_action(self, action: Any, agent: str = LEARNER) -> np.ndarray:
        what = _LEARNER_ACTION if agent == LEARNER else f"{agent}'s action"
        if self.discrete:
            return check_discrete_action(action, self.act_dim, (), what)
        return check_box_action(action, self._act_shape, what)


def _check_max_cycles(max_cycles: Any) -> None:
    """``None`` or a whole number >= 1 (``10.0`` is accepted; NaN, inf, strings and bools are not)."""
    if max_cycles is None:
        return
    try:
        whole = not isinstance(max_cycles, bool) and int(max_cycles) == max_cycles and max_cycles >= 1
    except (TypeError, ValueError, OverflowError):  # "10", NaN, inf: int() cannot take them
        whole = False
    if not whole:
        raise ValueError(f"max_cycles must be a positive integer or None, got {max_cycles!r}")


def _has_display() -> bool:
    """Whether a window could open ("human" rendering): on POSIX, an X11 or Wayland display."""
    return os.name != "posix" or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _task_render_mode(render_mode: str | None) -> str | None:
    """The render mode to build the task with: ``render_mode``, except ``"human"`` with no
    display, which gets ``None`` and a warning (MuJoCo would abort the process opening a
    window); the env then renders nothing and ``render()`` returns ``None``, as "human" does."""
    if render_mode == "human" and not _has_display():
        warnings.warn(
            "render_mode='human' but there is no display (DISPLAY is not set): no window will open and "
            "render() returns None; use render_mode='rgb_array' to get frames",
            UserWarning,
            stacklevel=4,
        )
        return None
    return render_mode


def _metadata(task: Any) -> dict[str, Any]:
    meta = dict(SocialInfluenceEnv.metadata)
    task_meta = getattr(task, "metadata", {}) or {}
    meta["render_modes"] = list(task_meta.get("render_modes", ["rgb_array"]))  # "human" works headless too (no window)
    meta["render_fps"] = task_meta.get("render_fps", 30)
    return meta


def paired_action_space(task_space: spaces.Box, *, gaussian: bool = False) -> spaces.Box:
    """The learner's action space in ``paired_action`` mode: ``[executed, deterministic]``.

    A Box of shape ``(2 A,)`` whose two halves each have the task's bounds and dtype. The
    first half is the action executed in the task, the second the learner's deterministic
    action on the same observation (e.g. its policy's mean), which the peers are compared with.

    :param task_space: the task's 1-D Box action space.
    :param gaussian: for a metric that compares Gaussian policies (``w2``): ``[executed, mean,
        std]``, ``(3 A,)``; the std part is any positive finite number of the dtype (from its
        smallest positive normal number to its largest).
    """
    low, high = [task_space.low, task_space.low], [task_space.high, task_space.high]
    if gaussian:
        finfo = np.finfo(task_space.dtype)
        low.append(np.full(task_space.shape, finfo.tiny, dtype=task_space.dtype))
        high.append(np.full(task_space.shape, finfo.max, dtype=task_space.dtype))
    return spaces.Box(low=np.concatenate(low), high=np.concatenate(high), dtype=task_space.dtype)



def parallel_env(task: Any, peers: Sequence[Any] | str | os.PathLike = (), **kwargs: Any) -> SocialInfluenceEnv:
    """Make a :class:`SocialInfluenceEnv` (arguments documented there)."""
    return SocialInfluenceEnv(task, peers, **kwargs)
