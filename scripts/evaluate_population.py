"""Evaluate a population store: return and uniqueness of every member, optionally against a reference.

    .venv/bin/python scripts/evaluate_population.py runs/hopper-ipd/population \
        --reference runs/hopper-ppo/population --episodes 10

For each member: deterministic return over ``--episodes`` episodes, its uniqueness to the other
members (``D^rho`` on its own evaluation states, min and mean), and with ``--reference`` its
uniqueness to the nearest member of the reference population (e.g. plain PPO).
``--json FILE`` writes the figures too.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import NoReturn

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ipd_zoo import Population, PopulationError, population_distance  # noqa: E402
from ipd_zoo.store.atomic import atomic_write_bytes  # noqa: E402
from agents.arguments import positive_int


def _fail(message: str) -> NoReturn:
    print(f"evaluate_population.py: error: {message}", file=sys.stderr)
    raise SystemExit(2)




def _open(path: Path, what: str) -> Population:
    """Open a store for reading, or fail in one line (with a hint for a run directory)."""
    try:
        store = Population(path)
    except PopulationError as exc:
        _fail(f"{what}: {exc}")
    if store.task is None or len(store) == 0:
        _fail(f"{what}: {path} holds no members")
    return store


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the usage itself is in --help)."""

    def error(self, message: str) -> NoReturn:
        _fail(message)


def main() -> None:
    parser = _Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("population", type=Path, help="population store directory (a run's DIR/population)")
    parser.add_argument("--reference", type=Path, help="a second store to measure uniqueness against (e.g. plain PPO)")
    parser.add_argument("--episodes", type=positive_int, default=10, help="deterministic episodes per member (default 10)")
    parser.add_argument("--seed", type=int, default=12345, help="seed of member i's episodes is SEED + i (default 12345)")
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    args = parser.parse_args()
    if args.json is not None and not args.json.parent.is_dir():
        _fail(f"--json: the folder {args.json.parent} does not exist")

    store = _open(args.population, "population")
    reference = []
    if args.reference:
        ref = _open(args.reference, "--reference")
        if ref.task != store.task:
            _fail(f"the reference population is of {ref.task}, not {store.task}")
        reference = [m.policy for m in ref.members()]
    # Imported only now: agents loads torch, which would slow every error above by seconds.
    from agents.reporting.evaluation import evaluate_policy, mean_pairwise_uniqueness, population_uniqueness

    members = store.members()
    evals = [evaluate_policy(m.policy, store.task, args.episodes, seed=args.seed + i) for i, m in enumerate(members)]
    matrix = population_uniqueness([m.policy for m in members], [e.states for e in evals])

    rows = []
    print(f"{store.task}: {len(members)} members, {args.episodes} deterministic episodes each")
    header = f"{'member':<12} {'return':>18} {'U min':>8} {'U mean':>8}"
    print(header + (f" {'U to reference':>15}" if reference else ""))
    for i, (m, e) in enumerate(zip(members, evals)):
        others = [j for j in range(len(members)) if j != i]
        row = {
            "name": m.name,
            "return_mean": float(e.returns.mean()),
            "return_std": float(e.returns.std()),
            "uniqueness_min": float(matrix[i, others].min()) if others else None,
            "uniqueness_mean": float(matrix[i, others].mean()) if others else None,
        }
        if reference:
            row["uniqueness_to_reference"] = min(population_distance(m.policy, r, e.states) for r in reference)
        rows.append(row)
        line = f"{m.name:<12} {row['return_mean']:>10.1f} ± {row['return_std']:<6.1f}"
        line += f" {row['uniqueness_min'] or float('nan'):>8.3f} {row['uniqueness_mean'] or float('nan'):>8.3f}"
        if reference:
            line += f" {row['uniqueness_to_reference']:>15.3f}"
        print(line)
    returns = np.array([r["return_mean"] for r in rows])
    print(f"population: return {returns.mean():.1f} ± {returns.std():.1f}, "
          f"mean pairwise uniqueness {mean_pairwise_uniqueness(matrix):.3f}")
    if args.json:
        payload = json.dumps({"task": store.task, "members": rows}, indent=2) + "\n"
        atomic_write_bytes(args.json, payload.encode())


if __name__ == "__main__":
    main()
