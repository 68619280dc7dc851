"""A single-agent Gymnasium view of the social-influence environment.

For learners that are not multi-agent (Stable-Baselines3, CleanRL): the learner is the agent,
the peers live inside. Semantics match :class:`~ipd_zoo.envs.parallel.SocialInfluenceEnv`; the
info dict carries the learner's keys plus per-peer arrays.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .parallel import LEARNER, SocialInfluenceEnv, parallel_env

__all__ = ["LearnerEnv", "learner_env"]


class LearnerEnv(gym.Env):
    """The learner's side of a :class:`SocialInfluenceEnv` as a ``gymnasium.Env``.

    :param social_env: the multi-agent environment to expose; it must hold all its peers
        (no :class:`~ipd_zoo.social_env.ExternalPeer`).

    ``info`` has ``"uniqueness"``, ``"constraint_terminated"``, ``"task_terminated"``, the task's
    own keys, and ``"peer_distance"``, ``"peer_uniqueness"``, ``"peer_vote"`` arrays of shape
    ``(M,)``. To compare the deterministic action instead of the executed one, call
    ``env.unwrapped.set_deterministic_action(mu)`` before ``step``.
    """

    def __init__(self, social_env: SocialInfluenceEnv):
        if social_env._external.any():
            raise ValueError("LearnerEnv needs every peer held by the environment (no ExternalPeer)")
        self.social_env = social_env
        self.observation_space = social_env.observation_space(LEARNER)
        self.action_space = social_env.action_space(LEARNER)
        self.metadata = dict(social_env.metadata)
        self.render_mode = social_env.render_mode
        self.spec = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        observations, infos = self.social_env.reset(seed=seed, options=options)
        return observations[LEARNER], infos[LEARNER]

    def set_deterministic_action(self, action: Any) -> None:
        """Compare this action (not the executed one) with the peers at the next ``step``."""
        self.social_env.set_deterministic_action(action)

    def step(self, action: Any):
        env = self.social_env
        observations, rewards, terminations, truncations, infos = env.step({LEARNER: action})
        info = infos[LEARNER]
        if env.num_peers:
            info["peer_distance"] = env.last_distances.copy()
            info["peer_uniqueness"] = env.last_decision.peer_uniqueness[0].copy()
            info["peer_vote"] = env.last_decision.votes[0].copy()
        return (
            observations[LEARNER],
            rewards[LEARNER],
            terminations[LEARNER],
            truncations[LEARNER],
            info,
        )

    def render(self):
        return self.social_env.render()

    def close(self) -> None:
        self.social_env.close()


def learner_env(task: Any, peers=(), **kwargs: Any) -> LearnerEnv:
    """``LearnerEnv(parallel_env(task, peers, **kwargs))``."""
    return LearnerEnv(parallel_env(task, peers, **kwargs))
