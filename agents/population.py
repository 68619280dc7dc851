"""Training a whole population, one member after another: PPO, IPD, WSR and TNB.

Member ``i`` trains against the frozen members ``0..i-1`` (plus any seeded peers), is frozen
into the population store, and becomes a peer for member ``i+1``. The run directory holds:

===========================  ==================================================================
``population/``              the store (:class:`ipd_zoo.Population`): one frozen member each
``metrics.csv``              one row per PPO iteration of every member
``tensorboard/member_NNN``   TensorBoard logs
``checkpoints/``             resumable training state of the member in progress
``eval/member_NNN.npz``      the member's deterministic evaluation returns and visited states
``summary.json``             evaluation return and uniqueness figures of every member
``run_config.json``          the settings; a resumed run must use the same ones
===========================  ==================================================================

Kill the run at any moment and start it again with the same settings: finished members are
kept, the member in progress continues from its last checkpoint (its episodes restart, so a
resumed run is not bit-identical to an uninterrupted one).
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np
import torch

from ipd_zoo.store.atomic import atomic_write_bytes as _atomic_write_bytes
from ipd_zoo.peers import FrozenMLP
from ipd_zoo.store.population import Population
from ipd_zoo.envs.vector import SocialInfluenceVectorEnv, make_vector_task

from .evaluation import evaluate_policy, mean_pairwise_uniqueness, population_uniqueness
from .ppo import PPO, PPOConfig

__all__ = [
    "METHODS",
    "DEFAULT_THRESHOLDS",
    "PopulationConfig",
    "train_population",
    "default_threshold",
    "auto_threshold",
    "summary_table",
]

METHODS = ("ppo", "ipd", "wsr", "tnb")
#: The paper's thresholds for its networks (Appendix D).
DEFAULT_THRESHOLDS = {"Hopper": 0.6, "Walker2d": 1.1, "HalfCheetah": 1.3}
METRIC_FIELDS = [
    "member",
    "iteration",
    "global_step",
    "episode_return_mean",
    "episode_length_mean",
    "episodes",
    "early_ratio",
    "uniqueness_mean",
    "sps",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clipfrac",
    "explained_variance",
    "learning_rate",
]
#: Settings that may change between a run and its resumption without changing its results.
RESUMABLE_CHANGES = ("progress", "checkpoint_every", "vectorization")


@dataclass
class PopulationConfig:
    """Settings of a population run (the command-line flags of ``train_population.py``)."""

    env: str = "Hopper-v5"
    method: str = "ipd"
    members: int = 3
    timesteps: int = 1_000_000
    threshold: float | str | None = None
    """r0; ``None`` for the per-task default, ``"auto"`` for the mean pairwise uniqueness of --peers-from"""
    start_step: int = 20
    constraint: str = "cumulative"
    bound: float = 0.1
    weight: float = 0.5
    hidden: tuple[int, ...] = (64, 64)
    num_envs: int = 8
    num_steps: int = 256
    vectorization: str = "sync"
    """how the env copies run: "sync" (one process) or "split" (shared over two processes)"""
    seed: int = 0
    out: str = "runs/population"
    peers_from: str | None = None
    select: str = "best"
    eval_episodes: int = 10
    checkpoint_every: int = 10
    progress: bool = True
    ppo: dict = field(default_factory=dict)
    """extra PPOConfig fields, e.g. {"ent_coef": 0.01}"""

    def validate(self) -> "PopulationConfig":
        try:
            gym.spec(self.env)
        except gym.error.Error as exc:
            raise ValueError(f"unknown environment {self.env!r}: {exc}") from None
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r}; expected one of {METHODS}")
        for name in ("members", "timesteps", "num_envs", "num_steps", "eval_episodes", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be positive, got {getattr(self, name)}")
        if self.timesteps < self.num_envs * self.num_steps:
            raise ValueError(
                f"--timesteps {self.timesteps} is less than one PPO batch "
                f"(--num-envs {self.num_envs} x --num-steps {self.num_steps})"
            )
        if self.start_step < 0:
            raise ValueError(f"--start-step must be >= 0, got {self.start_step}")
        if self.vectorization not in ("sync", "split"):
            raise ValueError(f"--vectorization must be 'sync' or 'split', got {self.vectorization!r}")
        if self.select not in ("best", "last"):
            raise ValueError(f"--select must be 'best' or 'last', got {self.select!r}")
        if self.threshold == "auto" and not self.peers_from:
            raise ValueError("--threshold auto needs --peers-from (a plain-PPO population to measure)")
        if isinstance(self.threshold, (int, float)) and not (self.threshold >= 0 and math.isfinite(self.threshold)):
            raise ValueError(f"--threshold must be a finite number >= 0, got {self.threshold}")
        if self.peers_from and not (Path(self.peers_from) / "manifest.json").exists():
            raise ValueError(f"--peers-from {self.peers_from!r} is not a population store (no manifest.json)")
        unknown = set(self.ppo) - set(PPOConfig.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown PPO settings {sorted(unknown)}")
        return self


def default_threshold(env_id: str) -> float:
    """The paper's threshold for the task family (0.6 Hopper, 1.1 Walker2d, 1.3 HalfCheetah; else 0.5)."""
    family = env_id.split("-")[0]
    return DEFAULT_THRESHOLDS.get(family, 0.5)


def auto_threshold(peers_store: Population, env_id: str, episodes: int = 3, seed: int = 0) -> float:
    """r0 = mean pairwise uniqueness of a (plain-PPO) population, on each member's own states."""
    members = peers_store.members()
    if len(members) < 2:
        raise ValueError(f"--threshold auto needs at least 2 members in {peers_store.path}, found {len(members)}")
    policies = [m.policy for m in members]
    states = [evaluate_policy(p, env_id, episodes, seed=seed + i).states for i, p in enumerate(policies)]
    return mean_pairwise_uniqueness(population_uniqueness(policies, states))


# ---------------------------------------------------------------------- small file helpers
def _atomic_write_json(path: Path, obj: Any) -> None:
    _atomic_write_bytes(path, (json.dumps(obj, indent=2, allow_nan=False, default=_json_default) + "\n").encode())


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def _finite_or_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


class _MetricsLog:
    """``metrics.csv``: appended row by row, trimmed to the checkpoint on resume."""

    def __init__(self, path: Path):
        self.path = path
        if not path.exists():
            _atomic_write_bytes(path, (",".join(METRIC_FIELDS) + "\n").encode())

    def trim(self, member: int, last_iteration: int) -> None:
        """Drop rows of ``member`` after ``last_iteration`` (and any half-written line)."""
        rows = []
        with open(self.path, newline="") as fh:
            for row in csv.DictReader(fh):
                if None in row or any(v is None for v in row.values()):
                    continue  # a line cut by a crash
                try:
                    if int(row["member"]) == member and int(row["iteration"]) > last_iteration:
                        continue
                    if int(row["member"]) > member:
                        continue
                except ValueError:
                    continue
                rows.append(row)
        buf = io.StringIO()
        writer = csv.DictWriter(buf, METRIC_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
        _atomic_write_bytes(self.path, buf.getvalue().encode())

    def append(self, row: dict[str, Any]) -> None:
        with open(self.path, "a", newline="") as fh:
            csv.DictWriter(fh, METRIC_FIELDS, extrasaction="ignore").writerow(
                {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}
            )


# ---------------------------------------------------------------------- the run
class PopulationRun:
    """One population run in ``config.out`` (see the module docstring for the layout)."""

    def __init__(self, config: PopulationConfig, log: Callable[[str], None] = print):
        self.cfg = config.validate()
        self.log = log
        self.out = Path(config.out)
        self.out.mkdir(parents=True, exist_ok=True)
        for sub in ("checkpoints", "eval", "tensorboard"):
            (self.out / sub).mkdir(exist_ok=True)
        self._check_run_config()
        self.store = Population(self.out / "population", task=config.env)
        self.seed_peers: list[FrozenMLP] = []
        if config.peers_from:
            source = Population(config.peers_from, create=False)
            if source.task is not None and source.task != config.env:
                raise ValueError(
                    f"--peers-from {config.peers_from!r} holds a population of {source.task}, not {config.env}"
                )
            self.seed_peers = source.peers()
        self.threshold = self._resolve_threshold()
        self.metrics = _MetricsLog(self.out / "metrics.csv")

    def _check_run_config(self) -> None:
        path = self.out / "run_config.json"
        mine = json.loads(json.dumps(asdict(self.cfg), default=_json_default))
        if path.exists():
            try:
                theirs = json.loads(path.read_text())
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path} is corrupt ({exc}); remove it or use another --out") from None
            differ = sorted(
                k for k in set(mine) | set(theirs) if k not in RESUMABLE_CHANGES and mine.get(k) != theirs.get(k)
            )
            if differ:
                detail = ", ".join(f"{k}: {theirs.get(k)!r} -> {mine.get(k)!r}" for k in differ)
                raise ValueError(f"{self.out} holds a run with other settings ({detail}); use another --out")
        _atomic_write_json(path, mine)

    def _resolve_threshold(self) -> float:
        cfg = self.cfg
        if cfg.threshold is None:
            return default_threshold(cfg.env)
        if cfg.threshold == "auto":
            cached = self.out / "auto_threshold.json"
            if cached.exists():
                return float(json.loads(cached.read_text())["threshold"])
            value = auto_threshold(Population(cfg.peers_from, create=False), cfg.env, seed=cfg.seed)
            _atomic_write_json(cached, {"threshold": value, "peers_from": cfg.peers_from})
            self.log(f"threshold auto: r0 = {value:.4f} (mean pairwise uniqueness of {cfg.peers_from})")
            return value
        return float(cfg.threshold)

    # ------------------------------------------------------------------ members
    def member_seed(self, index: int) -> int:
        return self.cfg.seed * 1000 + index

    def peers_for(self, index: int) -> list[FrozenMLP]:
        if self.cfg.method == "ppo":
            return []
        earlier = [m.policy for m in self.store.members() if m.index < index and m.promoted]
        return self.seed_peers + earlier

    def ppo_config(self) -> PPOConfig:
        cfg = self.cfg
        ppo = PPOConfig(num_envs=cfg.num_envs, num_steps=cfg.num_steps, actor_hidden=tuple(cfg.hidden))
        if cfg.method == "wsr":
            ppo = replace(ppo, uniqueness_weight=cfg.weight)
        if cfg.method == "tnb":
            ppo = replace(ppo, novelty_bisector=True)
        return replace(ppo, **cfg.ppo)

    def run(self) -> dict[str, Any]:
        for index in range(self.cfg.members):
            name = f"member_{index:03d}"
            if name in self.store:
                self.log(f"{name}: already in the store, skipped")
                continue
            self.train_member(index, name)
        summary = self.summarise()
        _atomic_write_json(self.out / "summary.json", summary)
        return summary

    def train_member(self, index: int, name: str) -> None:
        cfg = self.cfg
        peers = self.peers_for(index)
        envs = SocialInfluenceVectorEnv(
            make_vector_task(cfg.env, cfg.num_envs, vectorization=cfg.vectorization, keep_task_info=False),
            peers,
            threshold=self.threshold,
            start_step=cfg.start_step,
            constraint=cfg.constraint,
            bound=cfg.bound,
            enforce=cfg.method == "ipd",
        )
        seed = self.member_seed(index)
        ppo = PPO(envs, self.ppo_config(), cfg.timesteps, seed=seed)
        ckpt_path = self.out / "checkpoints" / f"{name}.pt"
        best: dict[str, Any] | None = None
        wall = 0.0
        if ckpt_path.exists():
            state = torch.load(ckpt_path, weights_only=False)
            ppo.load_state_dict(state["ppo"])
            best, wall = state["best"], state["wall_time_s"]
            self.log(f"{name}: resuming at iteration {ppo.iteration}/{ppo.num_iterations}")
        self.metrics.trim(index, ppo.iteration)

        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(self.out / "tensorboard" / name), purge_step=ppo.global_step or None)
        bar = _progress(cfg.progress, total=ppo.num_iterations * ppo.cfg.batch_size, initial=ppo.global_step, desc=name)
        try:
            while ppo.iteration < ppo.num_iterations:
                t0 = time.perf_counter()
                m = ppo.train_iteration()
                wall += time.perf_counter() - t0
                self.metrics.append({"member": index, **m})
                for key in ("episode_return_mean", "early_ratio", "uniqueness_mean", "sps", "entropy", "approx_kl"):
                    if math.isfinite(m[key]):
                        writer.add_scalar(f"train/{key}", m[key], m["global_step"])
                score = _selection_score(m)
                if score is not None and (best is None or score > best["score"]):
                    best = {"score": score, "policy": ppo.freeze(), "iteration": m["iteration"], "metrics": m}
                bar.update(ppo.cfg.batch_size)
                bar.set_postfix(
                    sps=f"{m['sps']:.0f}",
                    ret=f"{m['episode_return_mean']:.0f}",
                    early=f"{m['early_ratio']:.2f}",
                    refresh=False,
                )
                if ppo.iteration % cfg.checkpoint_every == 0 or ppo.iteration == ppo.num_iterations:
                    buf = io.BytesIO()
                    torch.save({"ppo": ppo.state_dict(), "best": best, "wall_time_s": wall}, buf)
                    _atomic_write_bytes(ckpt_path, buf.getvalue())
        finally:
            bar.close()
            writer.close()
            envs.close()

        if cfg.select == "best" and best is not None:
            policy, chosen = best["policy"], best["metrics"]
        else:
            policy, chosen = ppo.freeze(), None
        evaluation = evaluate_policy(policy, cfg.env, cfg.eval_episodes, seed=10_000 + seed)
        eval_path = self.out / "eval" / f"{name}.npz"
        buf = io.BytesIO()
        np.savez(buf, returns=evaluation.returns, lengths=evaluation.lengths, states=evaluation.states)
        _atomic_write_bytes(eval_path, buf.getvalue())
        metadata = {
            "task": cfg.env,
            "method": cfg.method,
            "threshold": self.threshold,
            "constraint": cfg.constraint,
            "seed": seed,
            "steps": ppo.global_step,
            "wall_time_s": wall,
            "final_return": float(evaluation.returns.mean()),
            "eval_return_std": float(evaluation.returns.std()),
            "selected": cfg.select if chosen is not None else "last",
            "selected_iteration": chosen["iteration"] if chosen else ppo.iteration,
            "early_ratio": _finite_or_none(chosen["early_ratio"]) if chosen else None,
            "num_peers": len(peers),
            "hidden": list(cfg.hidden),
        }
        self.store.freeze(policy, metadata=metadata, promote=True, name=name)
        self.log(
            f"{name}: eval return {evaluation.returns.mean():.1f} ± {evaluation.returns.std():.1f} "
            f"({ppo.global_step} steps, {wall:.0f} s)"
        )

    # ------------------------------------------------------------------ summary
    def summarise(self) -> dict[str, Any]:
        members = self.store.members()
        policies = [m.policy for m in members]
        states = []
        for m in members:
            path = self.out / "eval" / f"{m.name}.npz"
            if path.exists():
                states.append(np.load(path)["states"])
            else:  # evaluated elsewhere (e.g. a store copied in): measure again
                states.append(evaluate_policy(m.policy, self.cfg.env, self.cfg.eval_episodes, seed=m.index).states)
        matrix = population_uniqueness(policies, states) if members else np.zeros((0, 0))
        rows = []
        for i, m in enumerate(members):
            others = [j for j in range(len(members)) if j != i]
            earlier = [j for j in range(i)]
            md = m.metadata
            rows.append(
                {
                    "index": m.index,
                    "name": m.name,
                    "eval_return_mean": md.get("final_return"),
                    "eval_return_std": md.get("eval_return_std"),
                    "uniqueness_min": float(matrix[i, others].min()) if others else None,
                    "uniqueness_mean": float(matrix[i, others].mean()) if others else None,
                    "uniqueness_nearest_earlier": float(matrix[i, earlier].min()) if earlier else None,
                    "early_ratio": md.get("early_ratio"),
                    "steps": md.get("steps"),
                    "wall_time_s": md.get("wall_time_s"),
                    "selected_iteration": md.get("selected_iteration"),
                    "seed": md.get("seed"),
                }
            )
        returns = np.array([r["eval_return_mean"] for r in rows], dtype=float)
        return {
            "env": self.cfg.env,
            "method": self.cfg.method,
            "threshold": self.threshold,
            "members": rows,
            "population": {
                "return_mean": _finite_or_none(float(returns.mean())) if len(rows) else None,
                "return_std": _finite_or_none(float(returns.std())) if len(rows) else None,
                "uniqueness_mean": _finite_or_none(mean_pairwise_uniqueness(matrix)),
            },
            "uniqueness_matrix": matrix.tolist(),
            "config": asdict(self.cfg),
        }


def _selection_score(m: dict[str, float]) -> float | None:
    """The official rule: mean return x (1 - early ratio), on the iteration's finished episodes."""
    ret, early = m["episode_return_mean"], m["early_ratio"]
    if not (math.isfinite(ret) and math.isfinite(early)):
        return None
    return ret * (1.0 - early)


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def set_postfix(self, **kwargs: Any) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(enabled: bool, **kwargs: Any):
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(unit="step", unit_scale=True, dynamic_ncols=True, **kwargs)


def train_population(config: PopulationConfig, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Train (or resume) a population run; returns the summary written to ``summary.json``."""
    return PopulationRun(config, log).run()


def summary_table(summary: dict[str, Any]) -> str:
    """A plain-text table of the members: return, uniqueness to the nearest earlier member, early ratio."""

    def fmt(x: Any, spec: str) -> str:
        return "-" if x is None else format(x, spec)

    lines = [
        f"{summary['method'].upper()} population on {summary['env']} (threshold r0 = {summary['threshold']:.3g})",
        f"{'member':>8} {'return':>16} {'U nearest earlier':>18} {'U min (all)':>12} {'early ratio':>12}",
    ]
    for r in summary["members"]:
        ret = f"{fmt(r['eval_return_mean'], '.1f')} ± {fmt(r['eval_return_std'], '.1f')}"
        lines.append(
            f"{r['index']:>8} {ret:>16} {fmt(r['uniqueness_nearest_earlier'], '.3f'):>18} "
            f"{fmt(r['uniqueness_min'], '.3f'):>12} {fmt(r['early_ratio'], '.3f'):>12}"
        )
    pop = summary["population"]
    lines.append(
        f"population: return {fmt(pop['return_mean'], '.1f')} ± {fmt(pop['return_std'], '.1f')}, "
        f"mean pairwise uniqueness {fmt(pop['uniqueness_mean'], '.3f')}"
    )
    return "\n".join(lines)
