"""Screen a PPO setting on ten fresh Hopper seeds (issue 18): how many land in the hopping mode.

Trains ``--method ppo`` populations of 5 members with ``--seed 2`` and ``--seed 3`` (member seeds
2000-2004 and 3000-3004, the ten-seed baseline of benchmarks/RESULTS.md 5c), one after the other,
through the product's own command line, then prints one row per seed: the deterministic
evaluation return (10 episodes) of the kept policy (``--select``; the last iteration's by
default), and the training return over the last 5 iterations. Rerun the same command to resume (each population is resumable);
``--max-failures 2`` stops a setting as soon as it has missed the 9-of-10 target.
``--train-args=--compare-selections`` also prints, per seed, what each ``--select`` rule would have
kept (one run compares the rules: they train alike).

    python benchmarks/ppo_seed_screen.py --name logstd-0.7 --ppo '{"log_std_init": -0.7}' \\
        --out /work/runs/screen --timesteps 300000
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import subprocess
import sys
from pathlib import Path

SEEDS = (2, 3)
MEMBERS = 5


def _returns(run_dir: Path) -> list[float]:
    summary = run_dir / "summary.json"
    if not summary.exists():
        return []
    return [m["eval_return_mean"] for m in json.loads(summary.read_text())["members"]]


def train(name: str, ppo: str, out: Path, timesteps: int, env: str, bar: float, max_failures: int | None,
          select: str = "last", extra: tuple[str, ...] = ()) -> None:
    """Grow each population one member at a time (the command adds members to a finished
    population), so a setting that has already missed ``bar`` on ``max_failures`` seeds stops."""
    for seed in SEEDS:
        run_dir = out / f"{name}-s{seed}"
        for members in range(1, MEMBERS + 1):
            failures = sum(r < bar for s in SEEDS for r in _returns(out / f"{name}-s{s}"))
            if max_failures is not None and failures >= max_failures:
                print(f"{name}: {failures} seeds below {bar:g}: stopped (--max-failures {max_failures})", flush=True)
                return
            if len(_returns(run_dir)) >= members:
                continue
            command = [sys.executable, "-m", "agents.apps.train", "--env", env, "--method", "ppo",
                       "--members", str(members), "--seed", str(seed), "--timesteps", str(timesteps),
                       "--select", select, "--out", str(run_dir), "--no-progress"]
            if ppo:
                command += ["--ppo", ppo]
            command += list(extra)
            print("+", " ".join(command), flush=True)
            subprocess.run(command, check=True)


def late_training_return(metrics_csv: Path, member: int, last: int = 5) -> float:
    with metrics_csv.open() as f:
        rows = [r for r in csv.DictReader(f) if int(r["member"]) == member]
    values = [float(r["episode_return_mean"]) for r in rows[-last:] if r["episode_return_mean"] not in ("", "nan")]
    return sum(values) / len(values) if values else float("nan")


def report(name: str, out: Path, bar: float) -> None:
    print(f"\n{name}: seed, deterministic eval return (10 episodes), training return (last 5 iterations)")
    good = total = 0
    for seed in SEEDS:
        run_dir = out / f"{name}-s{seed}"
        if not (run_dir / "summary.json").exists():
            continue
        summary = json.loads((run_dir / "summary.json").read_text())
        for member in summary["members"]:
            late = late_training_return(run_dir / "metrics.csv", member["index"])
            total += 1
            good += member["eval_return_mean"] >= bar
            rules = member.get("eval_return_by_select")  # trained with --train-args=--compare-selections
            by_rule = "   " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(rules.items())) if rules else ""
            print(f"  {member['seed']}  {member['eval_return_mean']:8.1f} +- {member['eval_return_std']:6.1f}"
                  f"   train {late:8.1f}{by_rule}")
    print(f"  >= {bar:g}: {good} of {total}")


def _kept_returns(name: str, out: Path) -> dict[int, float]:
    """member seed -> deterministic evaluation return, over the setting's finished members."""
    kept = {}
    for seed in SEEDS:
        summary = out / f"{name}-s{seed}" / "summary.json"
        if summary.exists():
            kept.update({m["seed"]: m["eval_return_mean"] for m in json.loads(summary.read_text())["members"]})
    return kept


def compare(name: str, other: str, out: Path, bar: float) -> None:
    """The two settings seed by seed: the mean difference with its bootstrap interval and the
    sign-flip p. Paired only where the two train alike for a seed (e.g. two ``--select`` rules of
    one setting, whose training is the same row for row); otherwise read it as two samples, as the
    last line does (each setting resampled on its own, and a permutation p)."""
    from agents.reporting.intervals import (bootstrap_difference_interval, bootstrap_interval, permutation_test,
                                            sign_flip_test, verdict)

    a, b = _kept_returns(name, out), _kept_returns(other, out)
    seeds = sorted(set(a) & set(b))
    if not seeds:
        print(f"\n{name} vs {other}: no seed finished in both")
        return
    print(f"\n{name} vs {other}, seed by seed (deterministic eval return, 10 episodes)")
    for seed in seeds:
        print(f"  {seed}  {a[seed]:8.1f}  {b[seed]:8.1f}  {a[seed] - b[seed]:+8.1f}")
    diffs = [a[s] - b[s] for s in seeds]
    interval = bootstrap_interval(diffs)
    print(f"  >= {bar:g}: {sum(a[s] >= bar for s in seeds)} against {sum(b[s] >= bar for s in seeds)} of {len(seeds)}")
    print(f"  mean difference {interval.estimate:+.0f} [{interval.low:+.0f}, {interval.high:+.0f}] (bootstrap 95 %), "
          f"sign-flip p = {sign_flip_test(diffs):.3f}: {verdict(interval, 0.0)}")
    mine, theirs = [a[s] for s in seeds], [b[s] for s in seeds]
    apart = bootstrap_difference_interval(mine, theirs)
    print(f"  as two samples: {apart.estimate:+.0f} [{apart.low:+.0f}, {apart.high:+.0f}] (bootstrap 95 %), "
          f"permutation p = {permutation_test(mine, theirs):.3f}: {verdict(apart, 0.0)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--name", required=True, help="label of the setting (run folders are NAME-s2, NAME-s3)")
    parser.add_argument("--ppo", default="", help="PPO settings as JSON, passed to --ppo ('' = defaults)")
    parser.add_argument("--out", type=Path, required=True, help="folder of the runs (keep it outside the work tree)")
    parser.add_argument("--timesteps", type=int, default=300_000)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--bar", type=float, default=1000.0, help="return a seed must reach to count")
    parser.add_argument("--max-failures", type=int, default=None,
                        help="stop once this many seeds are below --bar (the target allows 1 of 10 at 300k: 2)")
    parser.add_argument("--select", default="last", choices=("best", "eval", "last"),
                        help="the members' --select: which iteration's policy is kept and evaluated (training is "
                        "the same under every choice, so two screens of one setting differ only in the kept policy)")
    parser.add_argument("--train-args", default="",
                        help="further flags for every member's train_population, e.g. '--hidden 256,256' "
                        "(settings that have a flag of their own are refused inside --ppo)")
    parser.add_argument("--compare", metavar="OTHER", default=None,
                        help="also print NAME against the setting OTHER (same --out) seed by seed, with the mean "
                        "difference's interval and a sign-flip test")
    parser.add_argument("--report-only", action="store_true", help="print the table of finished runs")
    args = parser.parse_args()
    if not args.report_only:
        train(args.name, args.ppo, args.out, args.timesteps, args.env, args.bar, args.max_failures, args.select,
              tuple(shlex.split(args.train_args)))
    report(args.name, args.out, args.bar)
    if args.compare:
        compare(args.name, args.compare, args.out, args.bar)


if __name__ == "__main__":
    main()
