"""The state metric's nearest-state search: the shipped linear scan against a kd-tree, per step.

The state metric (docs/mechanics.md) needs, at every step, the distance from the learner's
state to the nearest state of each peer's sample. This times, side by side in one process and
interleaved in rounds, three things on the same learner states:

* a plain ``Hopper-v5`` step (the reference every ratio is taken to),
* :class:`ipd_zoo.envs.state_scorer.StateScorer` (the scan the envs use),
* scipy's ``cKDTree``, one tree per peer's standardised sample (what the first version used),

with the samples of trained members (``STORE`` arguments, their evaluation states: recorded
samples where the store has them, else 10 deterministic episodes per member) and the learner's
states from the first member's own policy with exploration noise, so the learner moves where a
trained member moves, away from most peers. The ratios are the scorer's cost per step in plain
steps; a ParallelEnv step adds its own overhead on top (``scripts/bench_env.py``).

    python benchmarks/state_metric_search.py runs/a/population runs/b/population [--peers 9]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
from scipy.spatial import cKDTree

from ipd_zoo import Population
from ipd_zoo.envs.state_scorer import StateScorer, standardisation

TASK = "Hopper-v5"


def samples_and_policies(stores: list[Path], count: int) -> tuple[list, list]:
    from agents.evaluation.rollouts import evaluate_policy

    policies = [m.policy for store in stores for m in Population(store).members()]
    if len(policies) < 2:
        raise SystemExit("need at least two members in the stores given")
    samples = []
    for i, policy in enumerate(policies[1 : count + 1]):
        recorded = getattr(policy, "states", None)
        samples.append(recorded if recorded is not None else evaluate_policy(policy, TASK, 10, seed=100 + i).sample)
    return policies[0], samples


def learner_states(policy, steps: int, seed: int) -> np.ndarray:
    env = gym.make(TASK)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    seen = []
    while len(seen) < steps:
        action = np.clip(policy(obs[None])[0] + 0.3 * rng.normal(size=env.action_space.shape), -1, 1)
        obs, _, terminated, truncated, _ = env.step(action)
        seen.append(obs)
        if terminated or truncated:
            obs, _ = env.reset()
    return np.asarray(seen)


class KDTreeScorer:
    """The first version's search: one ``cKDTree`` per peer's standardised sample, exact queries."""

    def __init__(self, samples: list):
        self.stats = [standardisation(s) for s in samples]
        self.trees = [cKDTree((s.obs - m) / sd) for s, (m, sd) in zip(samples, self.stats)]
        self.norm = 1.0 / math.sqrt(samples[0].obs_dim)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.stack([t.query((obs - m) / sd)[0] for t, (m, sd) in zip(self.trees, self.stats)], axis=1) * self.norm


def per_call_us(fn, states: np.ndarray) -> float:
    start = time.perf_counter()
    for i in range(len(states)):
        fn(states[i : i + 1])
    return (time.perf_counter() - start) / len(states) * 1e6


def plain_step_us(actions: np.ndarray) -> float:
    env = gym.make(TASK)
    env.reset(seed=0)
    start = time.perf_counter()
    for action in actions:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    return (time.perf_counter() - start) / len(actions) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stores", nargs="+", type=Path, help="population stores of trained Hopper-v5 members")
    parser.add_argument("--peers", type=int, default=9, help="peers' samples (members after the first)")
    parser.add_argument("--steps", type=int, default=2000, help="learner states per round")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    learner, samples = samples_and_policies(args.stores, args.peers)
    states = learner_states(learner, args.steps, seed=1)
    actions = np.random.default_rng(2).uniform(-1, 1, (args.steps, 3))
    scan, tree = StateScorer(samples, states.shape[1]), KDTreeScorer(samples)
    np.testing.assert_allclose(scan(states[:200]), tree(states[:200]), rtol=1e-9, atol=1e-12)  # same numbers
    times: dict[str, list[float]] = {"plain step": [], "scan": [], "kd-tree": []}
    for _ in range(args.rounds):
        times["plain step"].append(plain_step_us(actions))
        times["scan"].append(per_call_us(scan, states))
        times["kd-tree"].append(per_call_us(tree, states))
    distances = scan(states)
    print(f"# state_metric_search: {TASK}, {len(samples)} peers ({', '.join(str(len(s.obs)) for s in samples)} states), "
          f"{args.steps} learner states x {args.rounds} rounds, {time.strftime('%Y-%m-%d %H:%M')}")
    print(f"# learner's distance to each peer: median {np.median(distances):.2f}, beyond 1: {(distances > 1).mean():.2f}")
    print("| search | us per step (median) | in plain steps |")
    print("|---|---:|---:|")
    for name, values in times.items():
        ratio = statistics.median(v / p for v, p in zip(values, times["plain step"]))
        print(f"| {name} | {statistics.median(values):.1f} | {ratio:.2f} |")


if __name__ == "__main__":
    main()
