"""Steps each member of finished runs took to a training return, read from their ``metrics.csv``.

The same measure as ``scripts/bench_time_to_return.py`` (a 5-iteration rolling mean of the
iterations' training returns, counting only iterations in which an episode ended), but read off
runs already trained, so ten seeds of a 1M grid give ten samples of "steps to 2000" for free,
where the benchmark times three fresh runs. Steps only: the runs' clocks were shared. A run whose
batch is smaller than the benchmark's 2048 steps is read with ``--iteration-steps 2048``: its rows
are pooled per 2048 steps, as the benchmark pools them.

    .venv/bin/python benchmarks/steps_to_return.py --target 2000 \
        benchmarks/data/ppo-hopper-1m-defaults-eval-amd/defaults-eval-s2 benchmarks/data/ppo-hopper-1m-w128-eval-amd/w128-eval-s2
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
from pathlib import Path


def _return(row: dict[str, str]) -> float | None:
    value = row["episode_return_mean"]
    return None if value in ("", "nan") or math.isnan(float(value)) else float(value)


def pooled(rows: list[dict[str, str]], iteration_steps: int) -> list[dict[str, str]]:
    """One member's rows pooled into iterations of ``iteration_steps`` env steps, as
    ``bench_time_to_return.py`` pools a batch smaller than its 2048: each pooled row ends at the last
    step of its block and carries the mean return of all its episodes (weighted by ``episodes``). A
    last block that is not whole is dropped, as the benchmark never records it.

    :raises ValueError: when the rows' batch (their first step) does not divide ``iteration_steps``.
    """
    if not rows:
        return []
    batch = int(rows[0]["global_step"])
    if batch < 1 or iteration_steps % batch:
        raise ValueError(f"a batch of {batch} steps (the first row's step) does not divide --iteration-steps "
                         f"{iteration_steps}")
    per_block = iteration_steps // batch
    out = []
    for start in range(0, len(rows) - per_block + 1, per_block):
        block = rows[start:start + per_block]
        if per_block == 1:  # a row is an iteration already: keep its figure as written
            out.append(block[0])
            continue
        weighted = [(_return(r), int(float(r["episodes"]))) for r in block]
        total = sum(n for value, n in weighted if value is not None)
        mean = sum(value * n for value, n in weighted if value is not None) / total if total else math.nan
        out.append({"global_step": block[-1]["global_step"], "episode_return_mean": str(mean)})
    return out


def steps_to(metrics: Path, target: float, window: int = 5,
             iteration_steps: int | None = None) -> dict[int, int | None]:
    """Member index -> the global step at which its rolling training return first reached ``target``
    (``None``: never).

    :param metrics: a run's ``metrics.csv``.
    :param target: the training return to reach.
    :param window: iterations of the rolling mean.
    :param iteration_steps: pool the rows of each block of this many steps into one iteration (its
        episodes' mean), as the benchmark does for ours' smaller batches; ``None``: a row is an iteration.
    """
    with metrics.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    by_member: dict[int, list[dict[str, str]]] = {}
    for row in rows:
        by_member.setdefault(int(row["member"]), []).append(row)
    reached: dict[int, int | None] = {}
    for member, member_rows in sorted(by_member.items()):
        if iteration_steps is not None:
            member_rows = pooled(member_rows, iteration_steps)
        returns: list[float | None] = []
        reached[member] = None
        for row in member_rows:
            returns.append(_return(row))
            if len(returns) < window:
                continue
            have = [r for r in returns[-window:] if r is not None]
            if have and statistics.fmean(have) >= target:
                reached[member] = int(row["global_step"])
                break
    return reached


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run directories (each with a metrics.csv)")
    parser.add_argument("--target", type=float, default=2000.0)
    parser.add_argument("--window", type=int, default=5)
    parser.add_argument("--iteration-steps", type=int, default=None,
                        help="pool each block of this many steps into one iteration (2048 for a run whose batch "
                             "is smaller, as bench_time_to_return.py does); default: a row is an iteration")
    args = parser.parse_args()
    if args.iteration_steps is not None and args.iteration_steps < 1:
        parser.error(f"--iteration-steps must be >= 1, got {args.iteration_steps}")
    for run in args.runs:
        path = run / "metrics.csv"
        if not path.is_file():
            raise SystemExit(f"{run}: no metrics.csv")
        try:
            reached = steps_to(path, args.target, args.window, args.iteration_steps)
        except ValueError as exc:
            raise SystemExit(f"{run}: {exc}") from None
        hits = sorted(s for s in reached.values() if s is not None)
        cells = ", ".join(f"m{m}: {'-' if s is None else f'{s:,}'}" for m, s in reached.items())
        print(f"{run}: {cells}  ({len(hits)} of {len(reached)} reached {args.target:g})")


if __name__ == "__main__":
    main()
