"""How much of their episodes trained members would keep under the state constraint, by r0 and bound.

The cumulative rule ends an episode once ``sum_{t >= tS} (U_t - r0) <= -b``: the bound ``b`` is a
budget of closeness a learner may spend (on the start every hopper shares, say) and must earn
back by going elsewhere. This replays fresh deterministic episodes of each member of the
``--learners`` stores against the members of ``--peers`` (a member is never its own peer) and
prints, for every ``(r0, b)``, the mean fraction of their natural length the episodes would keep,
per store. A workable setting keeps most of the episodes of members known to differ and little
of those of independent seeds (a plain-PPO store against itself). Evaluation rollouts only; the
stores are only read.

``--noise SIGMA`` adds Gaussian noise of that std to every action (a seeded stream), as a sampled
policy acts in training: a member whose mean action would be cut at step 300 but whose noisy
actions make it fall at step 250 is never cut in training (REPRODUCTION.md, run 13). The kept
fraction is then that of the noisy episodes' own, shorter, lengths.

    python benchmarks/state_budget.py --peers benchmarks/data/repro/hopper-5x1m-ppo/Hopper-v5/ppo/population \\
        --learners benchmarks/data/repro/hopper-5x1m-ppo/Hopper-v5/ppo/population \\
        benchmarks/data/repro/hopper-state-lagrangian/Hopper-v5/lagrangian/population \\
        benchmarks/data/repro/hopper-state-wsr/Hopper-v5/wsr/population \\
        benchmarks/data/repro/hopper-state-wsr/Hopper-v5/ipd/population
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
from state_metric_forms import fresh_episodes  # noqa: E402

from ipd_zoo import ConstraintSpec, Population, UniquenessConstraint  # noqa: E402
from ipd_zoo.envs.state_scorer import StateScorer  # noqa: E402


def kept_fraction(distances: list[np.ndarray], spec: ConstraintSpec) -> float:
    """Mean fraction of each episode's length kept under ``spec``, its per-step distances ``(T, M)`` given."""
    kept = []
    for d in distances:
        constraint = UniquenessConstraint(spec, d.shape[1], num_envs=1)
        length = len(d)
        for t in range(len(d)):
            if constraint.step(d[t : t + 1]).terminated[0]:
                length = t + 1
                break
        kept.append(length / len(d))
    return float(np.mean(kept))


def noisy(policy, sigma: float, seed: int):
    """``policy`` with Gaussian noise of std ``sigma`` on its actions, from a stream seeded by ``seed``."""
    if sigma < 0:
        raise ValueError(f"--noise must be >= 0, got {sigma}")
    if sigma == 0:
        return policy
    rng = np.random.default_rng(seed)

    def act(obs: np.ndarray) -> np.ndarray:
        mean = policy(obs)
        return mean + sigma * rng.standard_normal(mean.shape)

    return act


def label(path: str) -> str:
    parts = Path(path).resolve().parts
    return parts[-2] if parts[-1] == "population" else parts[-1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--peers", required=True, help="population store of the peers (members with state samples)")
    parser.add_argument("--learners", nargs="+", required=True, help="population stores whose members are replayed")
    parser.add_argument("--thresholds", type=float, nargs="+", default=[0.5, 0.6, 0.7, 0.8, 1.0])
    parser.add_argument("--bounds", type=float, nargs="+", default=[0.1, 10.0, 30.0, 100.0])
    parser.add_argument("--start-step", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=5, help="fresh episodes per member")
    parser.add_argument("--noise", type=float, default=0.0,
                        help="std of Gaussian noise added to every action (0: the mean action)")
    args = parser.parse_args(argv)

    peer_store = Population(args.peers)
    peers = list(peer_store.members())
    task = peer_store.task
    groups: dict[str, list[dict]] = {}
    for path in args.learners:
        name = label(path)
        while name in groups:
            name += "'"
        groups[name] = []
        for member in Population(path).members():
            own = [p for p in peers if Path(path).resolve() != Path(args.peers).resolve() or p.name != member.name]
            scorer = StateScorer([p.policy.states for p in own], peer_store.obs_dim)
            traces, returns, _ = fresh_episodes(noisy(member.policy, args.noise, member.index), task, args.episodes,
                                                31_000 + member.index)
            distances = [scorer(t) for t in traces]
            nearest = np.concatenate(distances).min(axis=1)
            print(f"{name}/{member.name}: return {returns.mean():.0f}, length {np.mean([len(t) for t in traces]):.0f}, "
                  f"nearest-peer distance median {np.median(nearest):.2f} ({len(own)} peers)", flush=True)
            groups[name].append({
                (r0, b): kept_fraction(distances, ConstraintSpec(threshold=r0, bound=b, start_step=args.start_step,
                                                                 metric="state"))
                for r0, b in itertools.product(args.thresholds, args.bounds)
            })
    noise = f", actions with noise of std {args.noise:g}" if args.noise else ""
    print(f"\nmean fraction of the episode kept (tS = {args.start_step}{noise}), per store [per member]\n")
    print("| r0 | b | " + " | ".join(groups) + " |")
    print("|---|---|" + "---|" * len(groups))
    for r0, b in itertools.product(args.thresholds, args.bounds):
        cells = [f"{np.mean([m[r0, b] for m in rows]):.2f} [{' '.join(f'{m[r0, b]:.2f}' for m in rows)}]"
                 for rows in groups.values()]
        print(f"| {r0:g} | {b:g} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
