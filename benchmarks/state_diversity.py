"""Several populations' state diversity in one reference population's state space, as ratios.

``ipd-report`` standardises states by its grid's own PPO population, so the raw state uniqueness of
two reports is not comparable. This puts every store given into the state space of the first (the
reference): each member's states from fresh deterministic evaluation episodes (its evaluation
seeds), the RBF-MMD between members, each member's distance to the nearest other member of its own
store (Definition 2's min form), and each store's mean of those over the reference's, with a
percentile-bootstrap 95 % interval (both stores resampled), as the report computes its ratios.

    python benchmarks/state_diversity.py benchmarks/data/repro/hopper-5x1m-ppo/Hopper-v5/ppo/population \\
        benchmarks/data/ppo-hopper-1m-w128-eval-amd/w128-eval-s3/population
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.evaluation.rollouts import evaluate_policy, evaluation_seed  # noqa: E402
from agents.evaluation.state_distance import StateSpace, state_distance_matrix  # noqa: E402
from agents.reporting.intervals import bootstrap_ratio_interval  # noqa: E402
from ipd_zoo import Population  # noqa: E402


def member_states(path: str, episodes: int) -> list[np.ndarray]:
    """Every member's visited states over ``episodes`` deterministic episodes on its evaluation seeds."""
    store = Population(path)
    return [evaluate_policy(m.policy, store.task, episodes, seed=evaluation_seed(m.metadata.get("seed", m.index))).states
            for m in sorted(store.members(), key=lambda m: m.index)]


def nearest_distances(states: list[np.ndarray], space: StateSpace) -> np.ndarray:
    """Each member's MMD to the nearest other member of its store."""
    n = len(states)
    if n < 2:
        raise ValueError("a store needs at least 2 members for a nearest-member distance")
    d = state_distance_matrix(states, space)
    return np.array([min(d[i, j] for j in range(n) if j != i) for i in range(n)])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("stores", nargs="+", help="population stores; the first is the reference")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes per member")
    args = parser.parse_args(argv)
    samples = {path: member_states(path, args.episodes) for path in args.stores}
    reference = args.stores[0]
    space = StateSpace.fit(samples[reference])
    nearest = {path: nearest_distances(states, space) for path, states in samples.items()}
    print(f"state space of {reference}; nearest-member RBF-MMD (min form), per member and mean\n")
    print("| store | per member | mean | / reference [95 %] |")
    print("|---|---|---|---|")
    for path, values in nearest.items():
        ratio = "1" if path == reference else str(bootstrap_ratio_interval(values, nearest[reference]))
        print(f"| {path} | {' '.join(f'{v:.3f}' for v in values)} | {values.mean():.3f} | {ratio} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
