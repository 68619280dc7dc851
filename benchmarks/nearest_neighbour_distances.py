"""A population's nearest-neighbour distances under a constraint metric: what an r0 is set against.

Each member plays deterministic episodes (member ``i`` on seed ``SEED + i``); entry ``[i, j]`` is
member ``i``'s mean distance to member ``j`` on member ``i``'s own states
(:func:`agents.evaluation.rollouts.population_uniqueness`: ``D^rho`` for an action metric; under
``state``, the distance to the states member ``j`` carries). Prints each member's nearest other
member and the mean off-diagonal entry, per metric.

    python benchmarks/nearest_neighbour_distances.py benchmarks/data/repro/hopper-5x1m-ppo/Hopper-v5/ppo/population \\
        --env Hopper-v5 --metrics state l2
"""

from __future__ import annotations

import argparse

import numpy as np

from agents.evaluation.rollouts import evaluate_policy, population_uniqueness
from ipd_zoo.store.population import Population


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("store", help="a population store (a run's population/ folder)")
    parser.add_argument("--env", required=True, help="the task, e.g. Hopper-v5")
    parser.add_argument("--metrics", nargs="+", default=["state", "l2"], help="constraint metrics to measure")
    parser.add_argument("--episodes", type=int, default=3, help="deterministic episodes per member")
    parser.add_argument("--seed", type=int, default=100, help="member i plays from seed SEED + i")
    args = parser.parse_args()
    policies = [m.policy for m in Population(args.store, create=False).members()]
    states = [evaluate_policy(p, args.env, args.episodes, seed=args.seed + i).states for i, p in enumerate(policies)]
    off_diagonal = ~np.eye(len(policies), dtype=bool)
    for metric in args.metrics:
        matrix = population_uniqueness(policies, states, metric)
        nearest = np.where(off_diagonal, matrix, np.inf).min(axis=1)
        print(f"{metric}: nearest per member {np.round(nearest, 3).tolist()}, "
              f"mean off-diagonal {matrix[off_diagonal].mean():.3f}")


if __name__ == "__main__":
    main()
