"""The ParallelEnv with peers that the caller runs itself (as RLlib or a custom learner would).

    .venv/bin/python examples/external_peers.py

``ipd_zoo.ExternalPeer()`` marks a peer whose action arrives in ``step``'s action dict; the
environment still measures distances, keeps uniqueness, collects votes and ends the episode.
Here the "framework" is a pair of torch policies evaluated in one batch per step. Everything
is seeded (torch's weights, the exploration noise, the task's reset), so the output is the same
every run; the threshold is the project's default for the task (1.3 for HalfCheetah).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn

import ipd_zoo
from agents.training import default_threshold

TASK = "HalfCheetah-v5"


def main() -> None:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)  # the exploration noise
    threshold = default_threshold(TASK)
    env = ipd_zoo.parallel_env(
        TASK,
        peers=[ipd_zoo.ExternalPeer(), ipd_zoo.ExternalPeer()],
        constraint=ipd_zoo.ConstraintSpec(threshold=threshold, vote_rule="all"),  # end only when both peers vote
    )
    obs_dim = env.observation_space("learner").shape[0]
    act_dim = env.action_space("learner").shape[0]
    frozen = nn.Sequential(nn.Linear(obs_dim, 64), nn.Tanh(), nn.Linear(64, 2 * act_dim), nn.Tanh())
    learner = nn.Sequential(nn.Linear(obs_dim, 64), nn.Tanh(), nn.Linear(64, act_dim), nn.Tanh())

    observations, _ = env.reset(seed=0)
    steps, votes = 0, np.zeros(2, dtype=int)
    while env.agents:
        obs = torch.as_tensor(observations["learner"], dtype=torch.float32)
        with torch.no_grad():
            mu = learner(obs).numpy()
            peer_0, peer_1 = frozen(obs).numpy().reshape(2, act_dim)  # both peers in one call
        actions = {"learner": mu + 0.1 * rng.standard_normal(act_dim), "peer_0": peer_0, "peer_1": peer_1}
        observations, rewards, terminations, truncations, infos = env.step(actions, deterministic_action=mu)
        votes += [infos["peer_0"]["vote"], infos["peer_1"]["vote"]]
        steps += 1
    if infos["learner"]["constraint_terminated"]:
        why = "the uniqueness constraint"
    else:
        why = "the time limit (a truncation)" if truncations["learner"] else "the task"
    print(f"{TASK}, r0 = {threshold:g}: episode of {steps} steps ended by {why}; "
          f"U = {infos['learner']['uniqueness']:.3f}; "
          f"steps with a vote: peer_0 {votes[0]}, peer_1 {votes[1]}")


if __name__ == "__main__":
    main()
