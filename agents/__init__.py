"""Learners: a fast vectorised PPO and the population methods built on it (IPD, WSR, TNB)."""

from .ppo import PPO, ActorCritic, PPOConfig, bisector

__all__ = ["PPO", "ActorCritic", "PPOConfig", "bisector"]
