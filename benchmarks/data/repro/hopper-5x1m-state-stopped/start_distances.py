"""Why state-IPD member 2 of REPRODUCTION run 6 ended every episode at step 21.

The state distance (the constraint's metric) of two policies' first 250 steps to each of the
seven peers member 2 trained against (the five PPO members and IPD members 0 and 1), mean over
five episodes (reset seeds 100-104), deterministic actions. Run from the repository root:

    .venv/bin/python benchmarks/data/repro/hopper-5x1m-state-stopped/start_distances.py
"""

import gymnasium as gym
import numpy as np

from ipd_zoo import Population
from ipd_zoo.envs.state_scorer import StateScorer

HERE = "benchmarks/data/repro"
ppo = Population(f"{HERE}/hopper-5x1m-ppo/Hopper-v5/ppo/population").peers()
ipd = Population(f"{HERE}/hopper-5x1m-state-stopped/Hopper-v5/ipd/population").peers()
peers = ppo + ipd
names = [f"ppo{i}" for i in range(len(ppo))] + [f"ipd{i}" for i in range(len(ipd))]
scorer = StateScorer([p.states for p in peers], 11)
print("sample sizes", [len(p.states) for p in peers])
for label, policy in (("IPD member 0 (hops, 3427)", ipd[0]), ("PPO member 0", ppo[0])):
    runs = []
    for episode in range(5):
        env = gym.make("Hopper-v5")
        obs, _ = env.reset(seed=100 + episode)
        distances = []
        for _ in range(300):
            distances.append(np.asarray(scorer(obs[None])).reshape(-1))
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            if terminated or truncated:
                break
        runs.append(np.array(distances))
    n = min(len(r) for r in runs)
    mean = np.mean([r[:n] for r in runs], axis=0)
    print(label)
    for t in (0, 10, 20, 21, 50, 100, 150, 200, 250):
        if t < n:
            print(f"  t={t:3d} " + " ".join(f"{name}:{d:.2f}" for name, d in zip(names, mean[t])))
