"""The native AEC version of :class:`~ipd_zoo.envs.parallel.SocialInfluenceEnv`.

Turn order is ``peer_0, ..., peer_{M-1}, learner``: the peers take their turns first and
accept any action or ``None`` (a held peer's action is the env's own; an
:class:`~ipd_zoo.peers.ExternalPeer`'s turn records the action it will be measured with),
and the learner's turn moves the task. The learner's reward lands on the learner, so a
library that files each agent's transition under its own turn (Tianshou) credits the right
agent. With ``peers_as_agents=False`` the learner is the only agent.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pettingzoo import AECEnv

from .parallel import LEARNER, SocialInfluenceEnv

__all__ = ["SocialInfluenceAECEnv", "env"]


class SocialInfluenceAECEnv(AECEnv):
    """Agent-by-agent turns over a :class:`~ipd_zoo.envs.parallel.SocialInfluenceEnv`.

    :param parallel: the env whose episode the turns play (its peers, constraint and task).
    """

    def __init__(self, parallel: SocialInfluenceEnv):
        super().__init__()
        self.parallel = parallel
        self.metadata = dict(parallel.metadata, is_parallelizable=True)
        self.render_mode = parallel.render_mode
        peers = [a for a in parallel.possible_agents if a != LEARNER]
        self.possible_agents = peers + [LEARNER]  # the learner moves the task, so it goes last
        self.state_space = parallel.state_space
        self.agents: list[str] = []
        self._observations: dict[str, np.ndarray] = {}
        self._pending: dict[str, Any] = {}

    def observation_space(self, agent: str):
        return self.parallel.observation_space(agent)

    def action_space(self, agent: str):
        return self.parallel.action_space(agent)

    def set_learner_policy(self, policy) -> None:
        """See :meth:`SocialInfluenceEnv.set_learner_policy`."""
        self.parallel.set_learner_policy(policy)

    def set_deterministic_action(self, action: Any) -> None:
        """See :meth:`SocialInfluenceEnv.set_deterministic_action`."""
        self.parallel.set_deterministic_action(action)

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        self._observations, infos = self.parallel.reset(seed=seed, options=options)
        self.agents = self.possible_agents[:]
        self.rewards = dict.fromkeys(self.agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0.0)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        self.infos = {a: infos[a] for a in self.agents}
        self._pending = {}
        self._turn = 0
        self.agent_selection = self.agents[0]

    def observe(self, agent: str) -> np.ndarray | None:
        obs = self._observations.get(agent)
        return None if obs is None else np.array(obs, copy=True)

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        self._cumulative_rewards[agent] = 0.0
        if agent != LEARNER:
            self._pending[agent] = action  # ignored by the env unless the peer is an ExternalPeer
            self._clear_rewards()
            self._turn += 1
            self.agent_selection = self.agents[self._turn]
            return
        self._learner_step(action)

    def _learner_step(self, action: Any) -> None:
        actions = {LEARNER: action, **self._pending}
        self._pending = {}
        observations, rewards, terminations, truncations, infos = self.parallel.step(actions)
        self._observations = observations
        self.rewards = {a: rewards[a] for a in self.agents}
        self.terminations = {a: terminations[a] for a in self.agents}
        self.truncations = {a: truncations[a] for a in self.agents}
        self.infos = {a: infos[a] for a in self.agents}
        self._accumulate_rewards()
        self._turn = 0
        self.agent_selection = self.agents[0]

    def state(self) -> np.ndarray:
        return self.parallel.state()

    def render(self, *args: Any, **kwargs: Any):
        return self.parallel.render()

    def close(self) -> None:
        self.parallel.close()


def env(task: Any, peers: Any = (), **kwargs: Any) -> SocialInfluenceAECEnv:
    """The AEC version of :func:`~ipd_zoo.envs.parallel.parallel_env` (same arguments)."""
    return SocialInfluenceAECEnv(SocialInfluenceEnv(task, peers, **kwargs))
