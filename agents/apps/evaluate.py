"""Command line of ``ipd-evaluate`` (also ``scripts/evaluate_population.py``): evaluate a population store.

    ipd-evaluate runs/hopper-ipd/population --reference runs/hopper-ppo/population --episodes 10

For each member: deterministic return over ``--episodes`` episodes, its uniqueness to the other
members (``D^rho`` on its own evaluation states, min and mean), and with ``--reference`` its
uniqueness to the nearest member of the reference population (e.g. plain PPO). Distances use
the action metric the members trained with (their recorded ``constraint_spec``; ``--metric``
to choose another).
``--json FILE`` writes the figures too (checked before the evaluation, written atomically).
Bad input is one line on stderr and exit status 2; Ctrl-C exits with status 130 and writes nothing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any, NoReturn, Sequence

import numpy as np

from ipd_zoo import ConstraintSpec, Population, PopulationError, get_metric, population_distance
from ipd_zoo.core.distances import METRICS
from ipd_zoo.fileio.atomic import atomic_write_bytes

from .arguments import positive_int
from .command import OneLineParser, fail, guarded
from .outputs import OutputError, check_output_file

__all__ = ["build_parser", "main"]

PROG = "ipd-evaluate"


def _fail(message: str) -> NoReturn:
    fail(PROG, message)


def _open(path: Path, what: str) -> Population:
    """Open a store for reading, or fail in one line (with a hint for a run directory)."""
    try:
        store = Population(path)
    except PopulationError as exc:
        _fail(f"{what}: {exc}")
    if store.task is None or len(store) == 0:
        _fail(f"{what}: {path} holds no members")
    return store


def build_parser() -> argparse.ArgumentParser:
    """The ``ipd-evaluate`` argument parser (every flag documented)."""
    parser = OneLineParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("population", type=Path, help="population store directory (a run's DIR/population)")
    parser.add_argument("--reference", type=Path, help="a second store to measure uniqueness against (e.g. plain PPO)")
    parser.add_argument("--episodes", type=positive_int, default=10, help="deterministic episodes per member (default 10)")
    parser.add_argument("--seed", type=int, default=12345, help="seed of member i's episodes is SEED + i (default 12345)")
    parser.add_argument("--metric", choices=METRICS, default=None,
                        help="action distance of the uniqueness figures (default: the one the members trained with, "
                        "else l2)")
    parser.add_argument("--json", type=Path, help="also write the figures to this file (its folder must exist)")
    return parser


def main(argv: Sequence[str] | None = None) -> None:
    """Run ``ipd-evaluate``; exits with status 2 and a one-line message on bad input, 130 on Ctrl-C.

    :param argv: the arguments (default: ``sys.argv[1:]``).
    """
    args = build_parser().parse_args(argv)
    if args.json is not None:
        try:  # before the evaluation, which takes minutes: a wrong --json fails at once
            check_output_file(args.json, "--json", parent_must_exist=True)
        except OutputError as exc:
            _fail(str(exc))
    store = _open(args.population, "population")
    reference = []
    if args.reference:
        ref = _open(args.reference, "--reference")
        if ref.task != store.task:
            _fail(f"the reference population is of {ref.task}, not {store.task}")
        reference = [m.policy for m in ref.members()]
    metric = args.metric if args.metric is not None else _recorded_metric(store)
    with guarded(PROG):
        _evaluate(store, reference, args, metric)


def _recorded_metric(store: Population) -> str:
    """The action metric the members trained under (``l2`` when none records one)."""
    found = {m.metadata["constraint_spec"].get("metric") for m in store.members()
             if isinstance(m.metadata.get("constraint_spec"), dict)} - {None}
    if len(found) > 1:
        _fail(f"the members of {store.path} trained under different metrics ({', '.join(sorted(map(str, found)))}): "
              "choose one with --metric")
    metric = found.pop() if found else "l2"
    if metric not in METRICS:
        _fail(f"the members of {store.path} record metric {metric!r}, which is not registered here; "
              f"choose one of {', '.join(METRICS)} with --metric")
    return metric


def _evaluate(store: Population, reference: list, args: argparse.Namespace, metric: str) -> None:
    from ipd_zoo.envs.pipeline import uniqueness_to_peers

    from ..evaluation.rollouts import evaluate_policy, mean_pairwise_uniqueness, population_uniqueness

    spec = ConstraintSpec(metric=metric)
    by_state = get_metric(metric).kind == "state"

    members = store.members()
    print(f"{store.task}: {len(members)} members, {args.episodes} deterministic episodes each, metric {metric}",
          flush=True)
    evals = [evaluate_policy(m.policy, store.task, args.episodes, seed=args.seed + i) for i, m in enumerate(members)]
    matrix = population_uniqueness([m.policy for m in members], [e.states for e in evals], metric)

    rows: list[dict[str, Any]] = []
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
            if by_state:  # the state metric is the envs' pipeline's own computation
                row["uniqueness_to_reference"] = uniqueness_to_peers(m.policy, reference, e.states, spec)
            else:
                row["uniqueness_to_reference"] = min(population_distance(m.policy, r, e.states, metric) for r in reference)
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
        payload = json.dumps({"task": store.task, "metric": metric, "members": rows}, indent=2) + "\n"
        atomic_write_bytes(args.json, payload.encode())
        print(f"written {args.json}")


if __name__ == "__main__":
    main()
