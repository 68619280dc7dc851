"""Replay the kept members of population stores under their own constraint, the peers they trained
against watching, and print one row per store.

Training ends an IPD learner's episodes on its *sampled* actions; the member is kept and judged by
its *mean* action. This plays each member's mean action on its evaluation seeds with its recorded
peers (``trained_against``) under its recorded constraint, and prints each member's plain
evaluation return beside its return up to the cut and the share of its episodes the constraint
ended (``ipd-report`` prints the same per population; this covers many stores at once). Stores are
only read; a store whose recorded peers cannot be found is reported as such and skipped.

    python benchmarks/own_constraint.py benchmarks/data/repro/*/Hopper-v5/ipd/population
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from agents.reporting.own_constraint import CONSTRAINT_EPISODES, check_store  # noqa: E402
from agents.runs.grid_results import GridResultsError  # noqa: E402
from ipd_zoo import Population, PopulationError  # noqa: E402


def row(path: str, episodes: int) -> str:
    """One markdown row: the store, its constraint, and per member ``plain / under (share ended)``."""
    store = Population(path)
    members = sorted(store.members(), key=lambda m: m.index)
    checks = check_store(store, episodes)
    spec = members[-1].metadata.get("constraint_spec", {}) if members else {}
    r0 = members[-1].metadata.get("threshold") if members else None
    cells = []
    for m in members:
        plain = m.metadata.get("final_return")
        check = checks.get(m.index)
        text = f"m{m.index} {plain:.0f}" if plain is not None else f"m{m.index}"
        cells.append(text + (f" / {check.return_under:.0f} ({check.cut_ratio:.0%})" if check else " (no peers)"))
    judged = list(checks.values())
    never = sum(1 for c in judged if c.cut_ratio == 0.0)
    return (f"| {path} | {spec.get('metric', '?')} | {r0:.3g} | {spec.get('bound', '?')} | "
            f"{members[0].metadata.get('selected', '?') if members else '?'} | {'; '.join(cells)} | "
            f"{never} of {len(judged)} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("stores", nargs="+", help="population stores of a method with peers")
    parser.add_argument("--episodes", type=int, default=CONSTRAINT_EPISODES, help="episodes per member")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    print("| store | metric | r0 | b | selection | member: plain return / return under its constraint "
          "(episodes ended) | members never ended |")
    print("|---|---|---|---|---|---|---|")
    for path in args.stores:
        try:
            print(row(path, args.episodes), flush=True)
        except (GridResultsError, PopulationError, OSError) as exc:
            print(f"| {path} | not replayed: {str(exc)[:200]} | | | | | |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
