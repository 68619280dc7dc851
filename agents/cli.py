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
    p.add_argument("--env", default=defaults.env, help="Gymnasium task id (Box actions), e.g. Hopper-v5, Walker2d-v5, HalfCheetah-v5")
    p.add_argument(
        "--method",
        choices=METHODS,
        default=defaults.method,
        help="ppo: independent seeds; ipd: constraint terminations; wsr: reward r + w(U - r0); tnb: task-novelty bisector",
    )
    p.add_argument("--members", type=int, default=defaults.members, help="number of policies to train")
    p.add_argument("--timesteps", type=int, default=defaults.timesteps, help="environment steps per member")
    p.add_argument(
        "--threshold",
        type=_threshold,
        default=None,
        help="uniqueness threshold r0; default per task "
        + ", ".join(f"{k} {v}" for k, v in DEFAULT_THRESHOLDS.items())
        + "; 'auto' = mean pairwise uniqueness of the --peers-from population",
    )
    p.add_argument("--start-step", type=int, default=defaults.start_step, help="steps of each episode before the constraint applies (tS)")
    p.add_argument(
        "--constraint",
        choices=("cumulative", "average", "instant"),
        default=defaults.constraint,
        help="termination rule: cumulative margin (official code), running average (Algorithm 1), or per step (Eq. 7)",
    )
    p.add_argument("--bound", type=float, default=defaults.bound, help="b of the cumulative rule: end when the summed margin <= -b")
    p.add_argument("--weight", type=float, default=defaults.weight, help="WSR weight w of the uniqueness margin")
    p.add_argument("--hidden", type=_hidden, default=defaults.hidden, help="actor hidden sizes, e.g. 64,64 or the paper's 32,10")
    p.add_argument("--num-envs", type=int, default=defaults.num_envs, help="parallel environments per member")
    p.add_argument("--num-steps", type=int, default=defaults.num_steps, help="steps per environment per PPO iteration")
    p.add_argument(
        "--vectorization",
        choices=("sync", "split"),
        default=defaults.vectorization,
        help="env copies in one process, or shared over two processes (same results, uses both cores)",
    )
    p.add_argument("--seed", type=int, default=defaults.seed, help="run seed (member i uses seed*1000 + i)")
    p.add_argument("--out", default=defaults.out, help="run directory (population store, metrics, logs, checkpoints)")
    p.add_argument("--peers-from", default=None, help="population store whose members seed the peer set (must be the same task)")
    p.add_argument(
        "--select",
        choices=("best", "last"),
        default=defaults.select,
        help="checkpoint kept per member: best mean_return x (1 - early_ratio), or the last",
    )
    p.add_argument("--eval-episodes", type=int, default=defaults.eval_episodes, help="deterministic evaluation episodes per member")
    p.add_argument("--checkpoint-every", type=int, default=defaults.checkpoint_every, help="PPO iterations between checkpoints")
    p.add_argument(
        "--ppo",
        type=_json_object,
        default={},
        help='extra PPO settings as JSON, e.g. \'{"ent_coef": 0.01, "gamma": 0.995}\'',
    )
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
