"""A population's nearest-neighbour distances under a constraint metric: what an r0 is set against.

Each member plays deterministic episodes (member ``i`` on seed ``SEED + i``); entry ``[i, j]`` is
member ``i``'s mean distance to member ``j`` on member ``i``'s own states
(:func:`agents.evaluation.rollouts.population_uniqueness`: ``D^rho`` for an action metric; under
``state``, the distance to the states member ``j`` carries). Prints each member's nearest other
member and the mean off-diagonal entry, per metric. For a state metric it also prints each
member's **own floor**: its distance to its own sample on these (fresh) episodes, the value a
learner that retraces a peer gets (0.02-0.03 for ``state``; for ``state-kernel`` the sample's
spread keeps it well above 0), so an r0 can be set between the floor and the neighbours, and the
**per-step spread**: the standard deviation, over member ``i``'s steps, of its distance to the
nearest other member (what a per-step novelty reward varies by), per member.

    python benchmarks/nearest_neighbour_distances.py benchmarks/data/repro/hopper-5x1m-ppo/Hopper-v5/ppo/population \\
        --env Hopper-v5 --metrics state l2
"""

from __future__ import annotations

import argparse

import numpy as np

from agents.evaluation.rollouts import evaluate_policy, population_uniqueness
from ipd_zoo import ConstraintSpec, get_metric
from ipd_zoo.envs.pipeline import state_scorer, uniqueness_to_peers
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
        if get_metric(metric).kind == "state":
            spec = ConstraintSpec(metric=metric)
            floor = [uniqueness_to_peers(p, [p], s, spec) for p, s in zip(policies, states)]
            print(f"{metric}: own floor per member {np.round(floor, 3).tolist()}")
            spread = [state_scorer([q for j, q in enumerate(policies) if j != i], s.shape[1], metric)(s).min(axis=1).std()
                      for i, s in enumerate(states)]
            print(f"{metric}: per-step std of the nearest other member's distance {np.round(spread, 3).tolist()}")


if __name__ == "__main__":
    main()
