"""Command line of ``train_population`` (also installed as ``ipd-train-population``)."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from .population import DEFAULT_THRESHOLDS, METHODS, PopulationConfig, PopulationRun, summary_table


def _threshold(text: str) -> float | str:
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'auto', got {text!r}") from None


def _hidden(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated sizes like 64,64, got {text!r}") from None
    if not sizes or any(s < 1 for s in sizes):
        raise argparse.ArgumentTypeError(f"hidden sizes must be positive, got {text!r}")
    return sizes


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    defaults = PopulationConfig()
    p = argparse.ArgumentParser(
        prog="train_population",
        description=(
            "Train a population of policies on one task, one member after another. With --method ipd "
            "each member trains against all earlier ones and its episodes end when it acts too much "
            "like them (Interior Policy Differentiation). Resumable: rerun the same command after a crash."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    def flag(name: str, help: str, **kwargs) -> None:
        """``--name``, defaulting to the PopulationConfig field of the same name."""
        kwargs.setdefault("default", getattr(defaults, name.replace("-", "_")))
        p.add_argument(f"--{name}", help=help, **kwargs)

    thresholds = ", ".join(f"{k} {v}" for k, v in DEFAULT_THRESHOLDS.items())
    flag("env", "Gymnasium task id (Box actions), e.g. Hopper-v5, Walker2d-v5, HalfCheetah-v5")
    flag("method", "ppo: independent seeds; ipd: constraint terminations; wsr: reward r + w(U - r0); "
         "tnb: task-novelty bisector", choices=METHODS)
    flag("members", "number of policies to train", type=int)
    flag("timesteps", "environment steps per member", type=int)
    flag("threshold", f"uniqueness threshold r0; default per task ({thresholds}); "
         "'auto' = mean pairwise uniqueness of the --peers-from population", type=_threshold)
    flag("start-step", "steps of each episode before the constraint applies (tS)", type=int)
    flag("constraint", "termination rule: cumulative margin (official code), running average (Algorithm 1), "
         "or per step (Eq. 7)", choices=("cumulative", "average", "instant"))
    flag("bound", "b of the cumulative rule: end when the summed margin <= -b", type=float)
    flag("weight", "WSR weight w of the uniqueness margin", type=float)
    flag("hidden", "actor hidden sizes, e.g. 64,64 or the paper's 32,10", type=_hidden)
    flag("num-envs", "parallel environments per member", type=int)
    flag("num-steps", "steps per environment per PPO iteration", type=int)
    flag("vectorization", "env copies in one process, or shared over two processes (same results)",
         choices=("sync", "split"))
    flag("seed", "run seed (member i uses seed*1000 + i)", type=int)
    flag("out", "run directory (population store, metrics, logs, checkpoints)")
    flag("peers-from", "population store whose members seed the peer set (must be the same task)")
    flag("select", "checkpoint kept per member: best mean_return x (1 - early_ratio), or the last",
         choices=("best", "last"))
    flag("eval-episodes", "deterministic evaluation episodes per member", type=int)
    flag("checkpoint-every", "PPO iterations between checkpoints", type=int)
    flag("ppo", 'extra PPO settings as JSON, e.g. \'{"ent_coef": 0.01, "gamma": 0.995}\'', type=_json_object)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    settings = vars(args)  # flag names are the PopulationConfig field names
    settings["progress"] = not settings.pop("no_progress")
    config = PopulationConfig(**settings)
    try:
        run = PopulationRun(config)  # checks every setting before any training
    except (ValueError, FileNotFoundError) as exc:
        print(f"train_population: error: {exc}", file=sys.stderr)
        return 2
    summary = run.run()
    print()
    print(summary_table(summary))
    print(f"\nwritten: {config.out}/summary.json, {config.out}/metrics.csv, {config.out}/population/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
