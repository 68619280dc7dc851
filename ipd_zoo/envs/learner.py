"""A single-agent Gymnasium view of the social-influence environment.

For learners that are not multi-agent (Stable-Baselines3, CleanRL): the learner is the agent,
the peers live inside. It is the learner-only view of
:class:`~ipd_zoo.envs.parallel.SocialInfluenceEnv` (``peers_as_agents=False``), so the
semantics and the info keys are the same: the learner's info, with the peers' figures as
arrays in ``info["peers"]``.

Registered with Gymnasium as ``ipd_zoo/<task id>`` (see :mod:`ipd_zoo.envs.registration`):
``gymnasium.make("ipd_zoo/Hopper-v5", peers=..., threshold=...)``.
"""

from __future__ import annotations

from typing import Any, Callable

import gymnasium as gym
import numpy as np

from .parallel import LEARNER, SocialInfluenceEnv

__all__ = ["LearnerEnv", "learner_env"]


class LearnerEnv(gym.Env):
    """The learner's side of a :class:`SocialInfluenceEnv` as a ``gymnasium.Env``.

    :param social_env: the environment to expose, in its learner-only form
        (``peers_as_agents=False``, every peer held by the env).

    The learner's deterministic action is found as in the multi-agent env: give
    ``learner_policy=`` (e.g. SB3's ``lambda obs: model.predict(obs, deterministic=True)[0]``),
    or call ``env.unwrapped.set_learner_policy(fn)`` / ``set_deterministic_action(mu)``.
    """

    def __init__(self, social_env: SocialInfluenceEnv):
        if social_env.peers_as_agents:
            raise ValueError("LearnerEnv needs the learner-only view: parallel_env(..., peers_as_agents=False)")
        self.social_env = social_env
        self.observation_space = social_env.observation_space(LEARNER)
        self.action_space = social_env.action_space(LEARNER)
        self.metadata = dict(social_env.metadata)
        self.render_mode = social_env.render_mode
        self.num_peers = social_env.num_peers

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        observations, infos = self.social_env.reset(seed=seed, options=options)
        return observations[LEARNER], infos[LEARNER]

    def set_deterministic_action(self, action: Any) -> None:
        """Compare this action (not the executed one) with the peers at the next ``step``."""
        self.social_env.set_deterministic_action(action)

    def set_learner_policy(self, policy: Callable[[np.ndarray], Any] | str | None) -> None:
        """``policy(obs) -> deterministic action``, called on ``s_t`` at every step."""
        self.social_env.set_learner_policy(policy)

    def step(self, action: Any):
        observations, rewards, terminations, truncations, infos = self.social_env.step({LEARNER: action})
        return (
            observations[LEARNER],
            rewards[LEARNER],
            terminations[LEARNER],
            truncations[LEARNER],
            infos[LEARNER],
        )

    def render(self):
        return self.social_env.render()

    def close(self) -> None:
        self.social_env.close()


def learner_env(task: Any, peers: Any = (), **kwargs: Any) -> LearnerEnv:
    """``LearnerEnv(parallel_env(task, peers, peers_as_agents=False, **kwargs))``."""
    if "peers_as_agents" in kwargs:
        raise TypeError("learner_env is always the learner-only view: do not pass peers_as_agents")
    return LearnerEnv(SocialInfluenceEnv(task, peers, peers_as_agents=False, **kwargs))
