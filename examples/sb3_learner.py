"""Train a Stable-Baselines3 PPO learner against frozen peers through the single-agent view.

    .venv/bin/python examples/sb3_learner.py --peers-from runs/hopper-ipd/population --timesteps 50000

The peers live inside the Gymnasium env (``ipd_zoo.learner_env``), so SB3 sees an ordinary
single-agent task whose episodes end early when the learner acts like a peer. Time limits stay
truncations (SB3 bootstraps them), unlike SuperSuit's vector wrapper, which drops them.
Without ``--peers-from`` a randomly initialised peer is used, to show the mechanics.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch.nn as nn
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

import ipd_zoo


class ConstraintCounter(BaseCallback):
    """Counts finished episodes and how many the uniqueness constraint ended."""

    def __init__(self):
        super().__init__()
        self.episodes = 0
        self.early = 0

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"]):
            if done:
                self.episodes += 1
                self.early += bool(info.get("constraint_terminated"))
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--peers-from", help="population store whose members are the peers")
    parser.add_argument("--threshold", type=float, default=1.5, help="r0 (the paper uses 0.6 on Hopper for its networks)")
    parser.add_argument("--timesteps", type=int, default=4096)
    args = parser.parse_args()

    if args.peers_from:
        peers = ipd_zoo.Population(args.peers_from, create=False).peers()
    else:
        probe = gym.make(args.env)
        obs_dim, act_dim = probe.observation_space.shape[0], probe.action_space.shape[0]
        peers = [nn.Sequential(nn.Linear(obs_dim, 32), nn.Tanh(), nn.Linear(32, act_dim), nn.Tanh())]
    env = ipd_zoo.learner_env(args.env, peers, threshold=args.threshold)
    model = PPO("MlpPolicy", env, n_steps=1024, batch_size=64, seed=0, verbose=0)
    counter = ConstraintCounter()
    model.learn(total_timesteps=args.timesteps, callback=counter)
    ratio = counter.early / max(counter.episodes, 1)
    print(f"{counter.episodes} episodes, {counter.early} ended by the uniqueness constraint ({ratio:.0%})")
    obs, _ = env.reset(seed=1)
    print("deterministic action on the first state:", np.round(model.predict(obs, deterministic=True)[0], 3))


if __name__ == "__main__":
    main()
