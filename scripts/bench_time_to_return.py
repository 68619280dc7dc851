"""Time to return: wall-clock seconds until PPO's training return first reaches a target.

Three learners, each as its user would run it, every iteration 2048 env steps (one rollout; ours:
one rollout of its batch, or several of a smaller batch):

* ``ours``: :class:`agents.PPO` with :class:`agents.PPOConfig` defaults (8 envs x 256 steps,
  128-128 networks, 1 torch thread) on ``ipd_zoo.make_vector_task(task, 8, keep_task_info=False)``,
  or with the fields ``--ours-ppo JSON`` sets (e.g. ``{"actor_hidden": [64, 64], "critic_hidden":
  [64, 64]}``, SB3's sizes and the defaults before 2026-12-23; recorded as ``ours_ppo`` in its runs,
  and the networks it trained as ``ours_hidden``: a record without that key is from before, when the
  defaults were 64-64). A batch that divides 2048 (e.g. ``{"num_steps": 128, "num_minibatches":
  16}``) updates 2048 / batch times per benchmark iteration; its episodes are pooled and recorded
  once per 2048 steps, so the rolling mean spans the same steps as the others'. Its learning rate anneals over
  ``total_timesteps = --max-steps``; with ``--ours-cores 2`` it steps the physics on two threads
  and runs the critic's half of each update on a second process (the trainer's ``--cores``; the
  same numbers, recorded as ``ours_cores``);
* ``sb3``: Stable-Baselines3's ``PPO("MlpPolicy", Monitor(gymnasium.make(task)), seed=seed)``
  with its defaults (1 env, n_steps 2048, batch 64, 10 epochs, constant learning rate) on the
  CPU (``device="cpu"``: SB3 itself advises the CPU for MLP policies) and torch's default
  thread count;
* ``cleanrl``: ``benchmarks/cleanrl_ppo.py``, CleanRL's ``ppo_continuous_action.py`` settings
  (1 env x 2048 steps, its wrappers, torch's default thread count); its learning rate anneals
  over ``total_timesteps = --max-steps``, as CleanRL's ``--total-timesteps``.

**The training return** of an iteration is the mean raw task return (stochastic policy, no
normalisation) of the episodes that ended during that iteration's 2048 steps; an iteration where
none ended has none. **The rolling mean** at iteration i (from i = ``--window``, 5) is the mean of
the returns of the last 5 iterations that have one (none if none of the 5 has). The run stops at
the first iteration whose rolling mean reaches the task's target (``reached``), or at
``--max-steps`` or ``--max-seconds`` (not reached: its best rolling mean is recorded). An
iteration is time-stamped when its update is done (ours: its last ``train_iteration`` returned; SB3:
its next rollout starts or ``learn`` returned; CleanRL: after its update).

**Times**, both recorded for every iteration and at the target:

* ``t_process``: seconds since the learner's process was spawned: Python's start-up, the
  imports (torch, SB3...), building the envs and the model, and training;
* ``t_loop``: seconds since the training loop started (envs and model built, just before the
  first reset), so the training itself. ``setup_s`` is the ``t_process`` at that moment.

Each (learner, task, seed) runs in its own fresh subprocess, one at a time, interleaved
seed-major (seed 0: every task x learner, then seed 1...) so that drifts in the machine's load
hit every learner alike. The JSON (``--out``) is rewritten atomically after each run and runs
already in it are skipped, so a killed benchmark resumes where it stopped (the run in flight is
redone). At the end a markdown table is printed (and written to ``--report``): per task and
learner the runs that reached the target, median times and steps, and the speed-up of ours over
each other learner as the median of per-seed ratios with the seeds at 5x or more and, below the
table, as the ratio of mean times with a bootstrap interval over the seeds (each learner's seeds
resampled on its own). Only that interval decides the 5x goal over SB3: above, below,
indistinguishable from it, or undecided where runs that did not reach the target make the ratio a
bound pointing the other way (at least 3 runs a side). ``--report-only`` trains nothing and tables
the runs in ``--out`` and in each ``--include FILE``: another results file of this benchmark, e.g.
SB3's seeds run in a second process beside ours' (each on its own core). ``--torch-threads N`` runs every learner with
N torch threads instead of its own default (on a loaded machine torch's default of one thread per
core can slow the baselines several times; say which was used).

    .venv/bin/python scripts/bench_time_to_return.py                       # the full benchmark (hours)
    .venv/bin/python scripts/bench_time_to_return.py --learners ours --seeds 0 --tasks Hopper-v5 \\
        --targets Hopper-v5=500 --max-steps 100000 --out /tmp/ttr.json     # a short check

Needs ``pip install -e .[bench]`` (Stable-Baselines3).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the child processes import agents/ and ipd_zoo/ from this checkout

from agents.apps.arguments import argparse_type, json_object, positive_int  # noqa: E402  (light: loads no torch)
from agents.learn.settings import field_default  # noqa: E402

if TYPE_CHECKING:
    from agents.reporting.intervals import Interval

PROG = "bench_time_to_return"
LEARNERS = ("ours", "sb3", "cleanrl")
#: Env steps per iteration, the same for all three learners (ours' default batch: 8 envs x 256 steps).
ITERATION_STEPS = 2048
#: What makes two records of one (learner, task, seed) the same run.
RUN_SETTINGS = ("target", "max_steps", "max_seconds", "window", "torch_threads")
PROGRESS_EVERY = 10  # iterations between progress lines on stderr
CHILD = "_child"  # argv[1] of a learner's subprocess
SPEED_UP_GOAL = 5.0  # issue 8: ours at least 5x faster than SB3


# ---------------------------------------------------------------------------------------- settings
def parse_names(text: str) -> tuple[str, ...]:
    """Comma-separated names, none repeated."""
    names = tuple(x.strip() for x in text.split(",") if x.strip())
    if not names:
        raise ValueError(f"expected comma-separated names, got {text!r}")
    if len(set(names)) != len(names):
        raise ValueError(f"a name is repeated in {text!r}")
    return names


def parse_learners(text: str) -> tuple[str, ...]:
    """Comma-separated learners, of :data:`LEARNERS`."""
    names = parse_names(text)
    unknown = [n for n in names if n not in LEARNERS]
    if unknown:
        raise ValueError(f"unknown learner {unknown[0]!r}; expected some of {', '.join(LEARNERS)}")
    return names


def parse_seeds(text: str) -> tuple[int, ...]:
    """Comma-separated integer seeds, none repeated."""
    try:
        seeds = tuple(int(x) for x in parse_names(text))
    except ValueError as exc:
        raise ValueError(f"expected comma-separated integer seeds like 0,1,2, got {text!r} ({exc})") from None
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"a seed is repeated in {text!r}")
    return seeds


def parse_targets(text: str) -> dict[str, float]:
    """``TASK=RETURN,...`` (a return may be ``inf`` or ``-inf``)."""
    targets: dict[str, float] = {}
    for part in parse_names(text):
        task, sep, value = part.partition("=")
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not sep or not task.strip() or math.isnan(number):
            raise ValueError(f"expected TASK=RETURN pairs like Hopper-v5=2000, got {part!r}")
        targets[task.strip()] = number
    return targets


def parse_optional_seconds(text: str) -> float | None:
    """A positive number of seconds, or ``none``."""
    if text.lower() == "none":
        return None
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"expected a number of seconds or 'none', got {text!r}") from None
    if not value > 0 or math.isinf(value):
        raise ValueError(f"expected a positive number of seconds, got {text!r}")
    return value


def parse_ppo_fields(text: str) -> dict[str, Any]:
    """A JSON object of :class:`agents.PPOConfig` fields (``{}``: the defaults)."""
    from agents.learn.ppo_config import check_ppo_settings  # light: loads no torch

    value = json_object(text)
    check_ppo_settings(value, owned={"torch_threads": "--torch-threads"}, where="--ours-ppo")
    return value


def parse_optional_threads(text: str) -> int | None:
    """A positive thread count, or ``default``."""
    return None if text.lower() == "default" else positive_int(text)


def _setting(default: Any, help: str, parse: Callable[[str], Any], show: str | None = None) -> Any:
    """A settings field with its command-line help and parser."""
    kind = {"default_factory": default} if callable(default) else {"default": default}
    return field(**kind, metadata={"help": help, "parse": parse, "show": show})


@dataclass(frozen=True)
class BenchSettings:
    """The benchmark's settings, one command-line flag each (``--max-steps`` for ``max_steps``)."""

    tasks: tuple[str, ...] = _setting(("Hopper-v5", "HalfCheetah-v5"), "comma-separated Gymnasium tasks", parse_names,
                                      "Hopper-v5,HalfCheetah-v5")
    targets: dict[str, float] = _setting(lambda: {"Hopper-v5": 2000.0, "HalfCheetah-v5": 1500.0},
                                         "target training return of each task, TASK=RETURN,...", parse_targets,
                                         "Hopper-v5=2000,HalfCheetah-v5=1500")
    learners: tuple[str, ...] = _setting(LEARNERS, f"comma-separated, of {', '.join(LEARNERS)}", parse_learners,
                                         ",".join(LEARNERS))
    seeds: tuple[int, ...] = _setting((0, 1, 2), "comma-separated seeds", parse_seeds, "0,1,2")
    max_steps: int = _setting(1_000_000, "env steps per run at most; also ours' and CleanRL's anneal horizon",
                              positive_int)
    max_seconds: float | None = _setting(None, "wall seconds per run at most (t_process), or none", parse_optional_seconds,
                                         "none")
    window: int = _setting(5, "iterations of the rolling mean", positive_int)
    torch_threads: int | None = _setting(None, "torch threads of every learner, or default (ours 1, the others "
                                         "torch's default)", parse_optional_threads, "default")
    ours_cores: int = _setting(1, "CPU cores of ours (its --cores): 2 steps the physics on two threads and runs the "
                               "critic's half of each update on a second process, with the same numbers", positive_int)
    ours_ppo: dict[str, Any] = _setting(dict, "PPOConfig fields of ours over its defaults, as JSON (the batch, "
                                        f"num_envs * num_steps, must divide {ITERATION_STEPS} steps: a smaller one is "
                                        "recorded once per 2048 steps)", parse_ppo_fields, "{}")
    out: Path = _setting(ROOT / "benchmarks" / "data" / "time_to_return.json", "results JSON (resumable)", Path,
                         "benchmarks/data/time_to_return.json")
    report: Path | None = _setting(None, "also write the markdown table here", Path, "print only")

    def validate(self) -> "BenchSettings":
        """Raise ``ValueError`` naming the first impossible setting; return ``self``."""
        missing = [t for t in self.tasks if t not in self.targets]
        if missing:
            raise ValueError(f"no target for {missing[0]}: add it to --targets, e.g. {missing[0]}=1000")
        if self.max_steps < ITERATION_STEPS:
            raise ValueError(f"--max-steps {self.max_steps} is less than one iteration ({ITERATION_STEPS} steps)")
        if "ours" in self.learners:
            ours_batches_per_iteration(self.ours_ppo)
        import gymnasium as gym  # the parent only: a learner's process imports what it needs itself

        for task in self.tasks:
            try:
                gym.spec(task)
            except gym.error.Error as exc:
                raise ValueError(f"unknown task {task!r}: {exc}") from None
        return self

    def run_settings(self, task: str, learner: str | None = None) -> dict[str, Any]:
        """What a record of ``task`` (by ``learner``) must match to be skipped (as written in the JSON):
        ours' records also carry ``ours_ppo`` when it sets anything (files from before have none) and
        ``ours_hidden``, the network sizes it trained."""
        settings = {"target": _finite(self.targets[task]), "max_steps": self.max_steps,
                    "max_seconds": self.max_seconds, "window": self.window, "torch_threads": self.torch_threads}
        if learner == "ours" and self.ours_ppo:
            settings["ours_ppo"] = dict(self.ours_ppo)
        if learner == "ours":
            settings["ours_hidden"] = ours_hidden(self.ours_ppo)
        if learner == "ours" and self.ours_cores != 1:  # files from before ran on one core
            settings["ours_cores"] = self.ours_cores
        return settings


def ours_hidden(ours_ppo: Mapping[str, Any] | None, legacy: bool = False) -> dict[str, list[int]]:
    """The actor's and critic's hidden sizes ours trains with: ``ours_ppo``'s, else PPOConfig's
    defaults (``legacy``: those before 2026-12-23, 64-64, with which a record without ``ours_hidden``
    trained wherever its ``ours_ppo`` was silent)."""
    from agents.learn.ppo_config import PPOConfig  # light: no torch
    from agents.training.config import LEGACY_PPO_DEFAULTS

    names = ("actor_hidden", "critic_hidden")
    base = LEGACY_PPO_DEFAULTS if legacy else {k: getattr(PPOConfig(), k) for k in names}
    return {k: list((ours_ppo or {}).get(k, base[k])) for k in names}


def _finite(x: float | None) -> float | None:
    """Strict JSON has no infinities: they are written as ``null``."""
    return x if x is not None and math.isfinite(x) else None


def build_parser() -> argparse.ArgumentParser:
    """One flag per :class:`BenchSettings` field, its help ending with the default."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in fields(BenchSettings):
        shown = f.metadata["show"] if f.metadata["show"] is not None else field_default(f)
        parser.add_argument(f"--{f.name.replace('_', '-')}", dest=f.name, default=field_default(f),
                            type=argparse_type(f.metadata["parse"]), help=f"{f.metadata['help']} (default: {shown})")
    # Not settings of a run: what this invocation does with the runs.
    parser.add_argument("--report-only", action="store_true",
                        help="train nothing: print (and write to --report) the table of the runs in --out and --include")
    parser.add_argument("--include", type=Path, action="append", default=[], metavar="FILE",
                        help="also put the runs of another results file of this benchmark in the table (e.g. SB3's "
                             "seeds, run in another process beside ours'); checked against the settings asked; "
                             "repeatable")
    return parser


# ------------------------------------------------------------------------- inside a learner's process
class ReturnTracker:
    """Times each iteration, keeps the curve and the rolling mean, and says when to stop.

    :param target: the return to reach.
    :param window: iterations of the rolling mean.
    :param max_seconds: stop once ``t_process`` passes this (``None``: no limit).
    :param spawned_at: ``time.time()`` when the parent spawned this process.
    :param label: names the run in progress lines.
    """

    def __init__(self, target: float, window: int, max_seconds: float | None, spawned_at: float, label: str):
        self.target, self.window, self.max_seconds = target, window, max_seconds
        self.spawned_at, self.label = spawned_at, label
        self.loop_start: float | None = None
        self.setup_s: float | None = None
        self.curve: dict[str, list] = {"steps": [], "t_process": [], "t_loop": [], "return": [], "episodes": [],
                                       "rolling": []}
        self.reached_at: dict[str, float | int] | None = None
        self.best_rolling: float | None = None
        self.stopped = "max_steps"

    def start_loop(self) -> None:
        """The training loop starts now (envs and model are built)."""
        self.loop_start = time.perf_counter()
        self.setup_s = time.time() - self.spawned_at

    def record(self, steps: int, returns: Sequence[float]) -> bool:
        """An iteration ended at ``steps`` env steps with these episode returns; ``True``: stop.

        :param steps: env steps so far.
        :param returns: the raw returns of the episodes that ended in this iteration.
        """
        if self.loop_start is None:
            raise RuntimeError("record() before start_loop()")
        t_loop = time.perf_counter() - self.loop_start
        t_process = time.time() - self.spawned_at
        c = self.curve
        c["steps"].append(int(steps))
        c["t_process"].append(round(t_process, 3))
        c["t_loop"].append(round(t_loop, 3))
        c["return"].append(round(float(statistics.fmean(returns)), 2) if returns else None)
        c["episodes"].append(len(returns))
        rolling = self._rolling()
        c["rolling"].append(None if rolling is None else round(rolling, 2))
        if rolling is not None and (self.best_rolling is None or rolling > self.best_rolling):
            self.best_rolling = rolling
        n = len(c["steps"])
        if rolling is not None and rolling >= self.target:
            self.reached_at = {"steps": int(steps), "t_process": t_process, "t_loop": t_loop, "iteration": n}
            self.stopped = "target"
        elif self.max_seconds is not None and t_process >= self.max_seconds:
            self.stopped = "max_seconds"
        if self.stopped != "max_steps" or n % PROGRESS_EVERY == 0:
            shown = "-" if rolling is None else f"{rolling:.0f}"
            print(f"[{self.label}] iteration {n}, {steps} steps, {t_process:.0f} s: rolling return {shown}"
                  + ("" if self.stopped == "max_steps" else f" -> stop ({self.stopped})"), file=sys.stderr, flush=True)
        return self.stopped != "max_steps"

    def _rolling(self) -> float | None:
        returns = self.curve["return"]
        if len(returns) < self.window:
            return None
        have = [r for r in returns[-self.window:] if r is not None]
        return statistics.fmean(have) if have else None

    def result(self) -> dict[str, Any]:
        """The run's record (without the run's settings, which the parent adds)."""
        c, hit = self.curve, self.reached_at
        return {
            "reached": hit is not None,
            "steps": hit["steps"] if hit else None,
            "t_process": round(hit["t_process"], 3) if hit else None,
            "t_loop": round(hit["t_loop"], 3) if hit else None,
            "iterations": len(c["steps"]),
            "best_rolling": None if self.best_rolling is None else round(self.best_rolling, 2),
            "stopped": self.stopped,
            "total_steps": c["steps"][-1] if c["steps"] else 0,
            "total_t_process": c["t_process"][-1] if c["steps"] else None,
            "total_t_loop": c["t_loop"][-1] if c["steps"] else None,
            "setup_s": None if self.setup_s is None else round(self.setup_s, 3),
            "curve": c,
        }


def _iterations(max_steps: int) -> int:
    return max_steps // ITERATION_STEPS


def ours_batches_per_iteration(ours_ppo: Mapping[str, Any]) -> int:
    """How many of ours' PPO iterations make one of the benchmark's (``ValueError`` naming the problem
    when the fields are not PPOConfig's or its batch does not divide ``ITERATION_STEPS``). A smaller
    batch updates more often on the same samples; pooling its episodes per 2048 steps keeps the rolling
    mean over the same steps as SB3's and CleanRL's."""
    from agents.learn.ppo_config import PPOConfig  # light: loads no torch

    known = {k: tuple(v) if k.endswith("_hidden") else v for k, v in ours_ppo.items()}
    try:
        cfg = PPOConfig(**known).validate()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"--ours-ppo: {exc}") from None
    if ITERATION_STEPS % cfg.batch_size:
        raise ValueError(f"--ours-ppo: the batch (num_envs * num_steps = {cfg.batch_size}) must divide the "
                         f"benchmark's iteration of {ITERATION_STEPS} steps")
    return ITERATION_STEPS // cfg.batch_size


def train_pooled(ppo: Any, tracker: ReturnTracker, pooled: int, iterations: int) -> None:
    """Train ``iterations`` benchmark iterations of ``pooled`` PPO updates each, recording each one's
    episodes together; stop when the tracker says so. (A last part-iteration, where the anneal horizon
    holds a few updates more, is not trained: it would never be recorded.)

    :param ppo: has ``train_iteration()`` (metrics with ``episode_return_mean`` and ``episodes``) and
        ``global_step``.
    """
    for _ in range(iterations):
        returns: list[float] = []
        for _ in range(pooled):
            # The returns of an update's episodes are given as their mean and count.
            m = ppo.train_iteration()
            returns += [float(m["episode_return_mean"])] * int(m["episodes"])
        if tracker.record(ppo.global_step, returns):
            return


def _run_ours(spec: Mapping[str, Any], tracker: ReturnTracker) -> dict[str, Any]:
    import torch

    from agents import PPO, PPOConfig
    from ipd_zoo import make_vector_task

    fields_set = dict(spec.get("ours_ppo") or {})
    if spec["torch_threads"] is not None:
        fields_set["torch_threads"] = spec["torch_threads"]
    fields_set.update({k: tuple(v) for k, v in fields_set.items() if k.endswith("_hidden")})  # JSON gives lists
    cfg = PPOConfig(**fields_set).validate()
    pooled = ITERATION_STEPS // cfg.batch_size  # the parent checked that it divides
    cores = int(spec.get("ours_cores", 1))
    envs = make_vector_task(spec["task"], cfg.num_envs, keep_task_info=False, physics_threads=cores)
    ppo = None
    try:
        ppo = PPO(envs, cfg, total_timesteps=spec["max_steps"], seed=spec["seed"], critic_process=cores >= 2)
        tracker.start_loop()
        train_pooled(ppo, tracker, pooled, ppo.num_iterations // pooled)
        in_two = ppo.updates_in_two
    finally:
        if ppo is not None:
            ppo.close()
        envs.close()
    return {"torch_threads_used": torch.get_num_threads(), "torch": torch.__version__, "cores": cores,
            "updates_on_two_processes": in_two}


def _run_sb3(spec: Mapping[str, Any], tracker: ReturnTracker) -> dict[str, Any]:
    import gymnasium as gym
    import stable_baselines3
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.monitor import Monitor

    if spec["torch_threads"] is not None:
        torch.set_num_threads(spec["torch_threads"])

    class EndOfIteration(BaseCallback):
        """Collects the Monitor's episode returns; an iteration ends when its update has run,
        i.e. when the next rollout starts (or ``learn`` returns)."""

        def __init__(self) -> None:
            super().__init__()
            self.returns: list[float] = []
            self.pending_steps: int | None = None
            self.stop = False

        def _on_rollout_end(self) -> None:
            self.pending_steps = self.model.num_timesteps

        def _on_rollout_start(self) -> None:
            self.close_iteration()

        def close_iteration(self) -> None:
            if self.pending_steps is not None:
                self.stop = tracker.record(self.pending_steps, self.returns)
                self.pending_steps, self.returns = None, []

        def _on_step(self) -> bool:
            if self.stop:  # one step into the next rollout: stop before it goes on
                return False
            self.returns.extend(float(info["episode"]["r"]) for info in self.locals["infos"] if "episode" in info)
            return True

    model = PPO("MlpPolicy", Monitor(gym.make(spec["task"])), seed=spec["seed"], device="cpu", verbose=0)
    if model.n_steps * model.n_envs != ITERATION_STEPS:
        raise RuntimeError(f"SB3's rollout is {model.n_steps * model.n_envs} steps, the benchmark's {ITERATION_STEPS}")
    hook = EndOfIteration()
    tracker.start_loop()
    model.learn(total_timesteps=_iterations(spec["max_steps"]) * ITERATION_STEPS, callback=hook)
    hook.close_iteration()
    model.env.close()
    return {"torch_threads_used": torch.get_num_threads(), "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__}


def _run_cleanrl(spec: Mapping[str, Any], tracker: ReturnTracker) -> dict[str, Any]:
    import torch

    path = ROOT / "benchmarks" / "cleanrl_ppo.py"
    module_spec = importlib.util.spec_from_file_location("cleanrl_ppo", path)
    assert module_spec is not None and module_spec.loader is not None, path
    cleanrl = importlib.util.module_from_spec(module_spec)
    sys.modules[module_spec.name] = cleanrl  # its dataclass looks itself up there
    module_spec.loader.exec_module(cleanrl)
    if spec["torch_threads"] is not None:
        torch.set_num_threads(spec["torch_threads"])
    settings = cleanrl.CleanRLSettings()
    if settings.num_steps != ITERATION_STEPS:
        raise RuntimeError(f"cleanrl_ppo's rollout is {settings.num_steps} steps, the benchmark's {ITERATION_STEPS}")
    cleanrl.train(spec["task"], _iterations(spec["max_steps"]) * ITERATION_STEPS, spec["seed"],
                  on_iteration=tracker.record, settings=settings, on_start=tracker.start_loop)
    return {"torch_threads_used": torch.get_num_threads(), "torch": torch.__version__}


RUNNERS: dict[str, Callable[[Mapping[str, Any], ReturnTracker], dict[str, Any]]] = {
    "ours": _run_ours, "sb3": _run_sb3, "cleanrl": _run_cleanrl,
}


def _child(spec_text: str) -> int:
    """A learner's process: train, then write the run's record to ``spec["result"]``."""
    import warnings

    warnings.filterwarnings("ignore")
    spec = json.loads(spec_text)
    label = f"{spec['learner']} {spec['task']} seed {spec['seed']}"
    tracker = ReturnTracker(spec["target"], spec["window"], spec["max_seconds"], spec["spawned_at"], label)
    used = RUNNERS[spec["learner"]](spec, tracker)
    import gymnasium
    import numpy

    record = {
        **tracker.result(),
        **used,
        "gymnasium": gymnasium.__version__,
        "numpy": numpy.__version__,
        "python": platform.python_version(),
        "machine": {"node": platform.node(), "cpus": os.cpu_count(), "platform": platform.platform()},
        "date": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    Path(spec["result"]).write_text(json.dumps(record, allow_nan=False))
    return 0


# ----------------------------------------------------------------------------------------- the parent
def _key(record: Mapping[str, Any]) -> tuple[str, str, int]:
    return record["learner"], record["task"], record["seed"]


def load_runs(path: Path) -> list[dict[str, Any]]:
    """The records already in ``path`` (none if it does not exist)."""
    if not path.exists():
        return []
    try:
        data = json.loads(path.read_text())
        runs = data["runs"]
        for r in runs:
            _key(r)
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{path} is not a results file of {PROG} ({type(exc).__name__}: {exc})") from None
    return runs


def write_runs(path: Path, runs: Sequence[Mapping[str, Any]]) -> None:
    """Atomically, one run per line (its curve included), so the file stays small and diffable."""
    from ipd_zoo.fileio.atomic import atomic_write_bytes
    from ipd_zoo.fileio.jsonio import to_jsonable

    head = {"benchmark": PROG, "iteration_steps": ITERATION_STEPS,
            "doc": "scripts/bench_time_to_return.py's docstring defines every field"}
    lines = [json.dumps(to_jsonable(r, "run"), allow_nan=False, separators=(",", ":")) for r in runs]
    text = json.dumps(head)[:-1] + ', "runs": [\n' + ",\n".join(lines) + "\n]}\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, text.encode("utf-8"))


def _check_resumable(runs: Sequence[Mapping[str, Any]], settings: BenchSettings, where: Path | None = None,
                     report_only: bool = False) -> None:
    """Refuse to mix runs of other settings into the same file or table (``where``: the file they
    came from, by default ``--out``; ``report_only``: nothing is trained, so the remedy is the flags)."""
    for r in runs:
        if r["task"] in settings.tasks:
            asked = settings.run_settings(r["task"], r["learner"])
            keys = (*RUN_SETTINGS, "ours_ppo", "ours_cores", "ours_hidden")  # absent on both sides for the defaults
            want, have = {k: asked.get(k) for k in keys}, {k: r.get(k) for k in keys}
            if r["learner"] == "ours" and have["ours_hidden"] is None:  # a record from before the key
                have["ours_hidden"] = ours_hidden(r.get("ours_ppo"), legacy=True)
            if want != have and r["learner"] in settings.learners and r["seed"] in settings.seeds:
                diff = ", ".join(f"{k} {have[k]} (asked: {want[k]})" for k in keys if want[k] != have[k])
                if where is not None or report_only:
                    raise ValueError(f"{where or settings.out}{' (--include)' if where else ''} has {r['learner']} "
                                     f"{r['task']} seed {r['seed']} with {diff}: pass the settings its runs were made "
                                     "with, or leave the file out of this table")
                raise ValueError(f"{settings.out} already has {r['learner']} {r['task']} seed {r['seed']} with {diff}; "
                                 "use another --out, or remove that file to start over")


def _chosen(record: Mapping[str, Any], settings: BenchSettings) -> bool:
    """Whether ``record`` is of one of the tasks, learners and seeds asked."""
    return (record["task"] in settings.tasks and record["learner"] in settings.learners
            and record["seed"] in settings.seeds)


def included_runs(paths: Sequence[Path], settings: BenchSettings) -> list[dict[str, Any]]:
    """The chosen runs of other results files (``--include``, with ``--report-only``), for the table
    only: e.g. SB3's seeds run in another process beside ours'. Each file must exist, be neither
    ``--out`` nor given twice, hold runs of ``settings`` and share no chosen (learner, task, seed)
    with ``--out`` or another included file."""
    seen = {_key(r): settings.out for r in load_runs(settings.out) if _chosen(r, settings)}
    files = {settings.out.resolve(): "--out"}
    runs: list[dict[str, Any]] = []
    for path in paths:
        if not path.exists():
            raise ValueError(f"--include {path}: no such file")
        if path.resolve() in files:
            raise ValueError(f"--include {path} is {files[path.resolve()]} already: give each file once")
        files[path.resolve()] = "an earlier --include"
        these = [r for r in load_runs(path) if _chosen(r, settings)]
        _check_resumable(these, settings, where=path)
        for r in these:
            if _key(r) in seen:
                learner, task, seed = _key(r)
                raise ValueError(f"{learner} {task} seed {seed} is in both {seen[_key(r)]} and {path}: "
                                 "keep one of the two runs")
            seen[_key(r)] = path
        runs += these
    return runs


def run_one(settings: BenchSettings, learner: str, task: str, seed: int) -> dict[str, Any]:
    """Train one (learner, task, seed) in a fresh Python process; return its record."""
    with tempfile.TemporaryDirectory(prefix="ttr-") as tmp:
        result = Path(tmp) / "run.json"
        spec = {"learner": learner, "task": task, "seed": seed, "target": settings.targets[task],
                "max_steps": settings.max_steps, "max_seconds": settings.max_seconds, "window": settings.window,
                "torch_threads": settings.torch_threads, "ours_ppo": settings.ours_ppo,
                "ours_cores": settings.ours_cores, "result": str(result)}
        spec["spawned_at"] = time.time()
        done = subprocess.run([sys.executable, str(Path(__file__).resolve()), CHILD, json.dumps(spec)], cwd=ROOT)
        if done.returncode != 0 or not result.exists():
            raise RuntimeError(f"the {learner} run on {task}, seed {seed} failed (exit status {done.returncode}; "
                               "its error is above)")
        record = json.loads(result.read_text())
    return {"learner": learner, "task": task, "seed": seed, **settings.run_settings(task, learner), **record}


def _log(line: str) -> None:
    print(line, flush=True)  # before the next child's own lines


def run_all(settings: BenchSettings, log: Callable[[str], None] = _log) -> list[dict[str, Any]]:
    """Every run not yet in ``settings.out``, seed-major; returns all the file's records."""
    runs = load_runs(settings.out)
    _check_resumable(runs, settings)
    done = {_key(r) for r in runs}
    for seed in settings.seeds:
        for task in settings.tasks:
            for learner in settings.learners:
                if (learner, task, seed) in done:
                    log(f"skip {learner} {task} seed {seed}: already in {settings.out}")
                    continue
                log(f"run {learner} {task} seed {seed} (target {settings.targets[task]:g})")
                record = run_one(settings, learner, task, seed)
                runs.append(record)
                write_runs(settings.out, runs)
                where = (f"reached in {record['t_process']:.1f} s ({record['t_loop']:.1f} s of training), "
                         f"{record['steps']} steps" if record["reached"] else
                         f"not reached ({record['stopped']}; best rolling mean {record['best_rolling']})")
                log(f"  {learner} {task} seed {seed}: {where}")
    return runs


# ------------------------------------------------------------------------------------------ the report
def _median(xs: Sequence[float], digits: int = 1) -> str:
    return f"{statistics.median(xs):.{digits}f}" if xs else "-"


def _speed_ups(ours: Mapping[int, Mapping], other: Mapping[int, Mapping], time_key: str) -> list[tuple[float, str]]:
    """Per seed: other's time / ours (``=``), or a bound where one of them did not reach the target."""
    out = []
    for seed in sorted(set(ours) & set(other)):
        a, b = ours[seed], other[seed]
        ta, tb = _run_time(a, time_key), _run_time(b, time_key)
        if not ta or tb is None:
            continue
        kind = "=" if a["reached"] and b["reached"] else ">=" if a["reached"] else "<=" if b["reached"] else "?"
        out.append((tb / ta, kind))
    return out


def _speed_up_cell(values: list[tuple[float, str]]) -> str:
    if not values:
        return "-"
    shown = ", ".join(("" if k == "=" else "≥" if k == ">=" else "≤" if k == "<=" else "?") + f"{v:.2f}" for v, k in values)
    if all(k == "=" for _, k in values):
        return f"**{statistics.median(v for v, _ in values):.2f}x** ({shown})"
    return f"({shown})"


def _run_time(record: Mapping[str, Any], time_key: str) -> float | None:
    """A run's time to the target, or its whole run's where it did not reach it (a lower bound)."""
    return record[time_key] if record["reached"] else record["total_" + time_key]


#: Runs a side needs before the interval of the speed-up decides anything: a percentile bootstrap of
#: two runs has three distinct means, and an interval far too narrow.
MIN_RUNS_TO_DECIDE = 3


def speed_up_interval(ours: Mapping[int, Mapping], other: Mapping[int, Mapping], time_key: str,
                      level: float = 0.95) -> tuple[Interval, str] | None:
    """The other learner's mean time over its runs / ours' mean time, with a bootstrap interval
    that resamples each side on its own: the two learners share seed numbers, not random streams,
    so their runs are not pairs. Runs without a positive, finite time are left out; ``None`` with
    fewer than 2 runs left on a side.

    The second item says what the figure is: ``"="``; ``">="`` where some of the other's runs did not
    reach the target (their whole runs are lower bounds of their times, so the ratio is one too);
    ``"<="`` where some of ours did not; ``"?"`` where both sides have such runs.
    """
    from agents.reporting.intervals import bootstrap_ratio_interval  # numpy only

    def usable(runs: Mapping[int, Mapping]) -> list[Mapping]:
        return [r for r in runs.values() if (t := _run_time(r, time_key)) is not None and 0 < t < math.inf]

    ours_runs, other_runs = usable(ours), usable(other)
    if len(ours_runs) < 2 or len(other_runs) < 2:
        return None
    interval = bootstrap_ratio_interval([_run_time(r, time_key) for r in other_runs],
                                        [_run_time(r, time_key) for r in ours_runs], level=level)
    ours_short = not all(r["reached"] for r in ours_runs)
    other_short = not all(r["reached"] for r in other_runs)
    kind = "?" if ours_short and other_short else "<=" if ours_short else ">=" if other_short else "="
    return interval, kind


def speed_up_verdict(interval: Interval, kind: str, goal: float) -> str:
    """``above``, ``below`` or ``indistinguishable from`` ``goal`` by the interval; a bound decides
    only in its own direction (``undecided``)."""
    from agents.reporting.intervals import verdict

    said = verdict(interval, goal)
    if kind == "=" or (kind == ">=" and said == "above") or (kind == "<=" and said == "below"):
        return "indistinguishable from" if said == "indistinguishable" else said
    return "undecided (a bound) against"


def _interval_line(task: str, learner: str, ours: Mapping[int, Mapping], other: Mapping[int, Mapping]) -> str | None:
    found = speed_up_interval(ours, other, "t_process")
    if found is None:
        return None
    interval, kind = found
    sign = {"=": "", ">=": "≥", "<=": "≤", "?": "?"}[kind]
    line = (f"{task}: ours' speed-up over {learner} as mean times, {interval.n} of its runs against "
            f"{len(ours)} of ours (t_process): {sign}{interval.estimate:.2f}x [{interval.low:.2f}, "
            f"{interval.high:.2f}] (bootstrap {interval.level * 100:g} %, each learner's seeds resampled on its own)")
    if learner == "sb3":
        if min(interval.n, len(ours)) < MIN_RUNS_TO_DECIDE:
            line += f": too few runs to decide the {SPEED_UP_GOAL:g}x goal (at least {MIN_RUNS_TO_DECIDE} a side)"
        else:
            line += f": {speed_up_verdict(interval, kind, SPEED_UP_GOAL)} the {SPEED_UP_GOAL:g}x goal"
    return line


def report(runs: Sequence[Mapping[str, Any]], settings: BenchSettings) -> str:
    """The markdown table of the runs of ``settings``' tasks, learners and seeds."""
    chosen = [r for r in runs if r["task"] in settings.tasks and r["learner"] in settings.learners
              and r["seed"] in settings.seeds]
    machines = sorted({(r["machine"]["node"], r["machine"]["cpus"]) for r in chosen})
    dates = sorted(r["date"][:10] for r in chosen)
    threads = sorted({f"{r['learner']} {r['torch_threads_used']}" for r in chosen})
    versions = sorted({f"torch {r['torch']}" for r in chosen} | {f"SB3 {r['stable_baselines3']}" for r in chosen
                                                              if "stable_baselines3" in r})
    lines = [
        f"# {PROG}: wall seconds to a {settings.window}-iteration rolling training return "
        f"(iterations of {ITERATION_STEPS} steps), cap {settings.max_steps} steps"
        + (f" / {settings.max_seconds:g} s" if settings.max_seconds else ""),
        f"machine{'s' if len(machines) > 1 else ''}: " + "; ".join(f"{n} ({c} cores)" for n, c in machines)
        + (f"; {dates[0]}..{dates[-1]}" if dates else "") + "; " + ", ".join(versions)
        + "; torch threads: " + ", ".join(threads)
        + (f"; ours with PPOConfig fields {json.dumps(settings.ours_ppo)}" if settings.ours_ppo else "")
        + (f"; ours on {settings.ours_cores} cores (--ours-cores)" if settings.ours_cores != 1 else ""),
        "t_process: from the learner's process start (imports, env and model built); t_loop: training only. "
        "Speed-up: the other's time / ours, per seed (≥/≤: a bound, one of the two did not reach the target "
        "and its whole run is used), median in bold.",
        "",
        "| task | target | learner | reached | t_process (median s) | t_loop (median s) | steps (median) "
        "| ours' speed-up, t_process | ours' speed-up, t_loop |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    verdicts = []
    for task in settings.tasks:
        by_learner = {lr: {r["seed"]: r for r in chosen if r["task"] == task and r["learner"] == lr}
                      for lr in settings.learners}
        for learner in settings.learners:
            rs = list(by_learner[learner].values())
            hit = [r for r in rs if r["reached"]]
            best = [r["best_rolling"] for r in rs if not r["reached"] and r["best_rolling"] is not None]
            reached = f"{len(hit)}/{len(rs)}" + (f" (best {max(best):.0f})" if best else "")
            if learner != "ours" and "ours" in by_learner:
                cells = [_speed_up_cell(_speed_ups(by_learner["ours"], by_learner[learner], k))
                         for k in ("t_process", "t_loop")]
            else:
                cells = ["", ""]
            lines.append(f"| {task} | {settings.targets[task]:g} | {learner} | {reached} "
                         f"| {_median([r['t_process'] for r in hit])} | {_median([r['t_loop'] for r in hit])} "
                         f"| {_median([r['steps'] for r in hit], 0)} | {cells[0]} | {cells[1]} |")
        if "ours" in by_learner and "sb3" in by_learner:
            values = _speed_ups(by_learner["ours"], by_learner["sb3"], "t_process")
            if values:
                med = statistics.median(v for v, _ in values)
                exact = all(k == "=" for _, k in values)
                at_goal = sum(v >= SPEED_UP_GOAL and k in ("=", ">=") for v, k in values)
                verdicts.append(f"{task}: ours {med:.2f}x SB3's speed (t_process, median per seed"
                                f"{'' if exact else ', with bounds'}); at least {SPEED_UP_GOAL:g}x on {at_goal} of "
                                f"{len(values)} seeds")
        for learner in settings.learners:
            if learner != "ours" and "ours" in by_learner:
                line = _interval_line(task, learner, by_learner["ours"], by_learner[learner])
                if line is not None:
                    verdicts.append(line)
    if verdicts:
        lines += [""] + verdicts
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; returns the exit status (2 for bad settings, 1 when a run failed).

    :param argv: the arguments (default: ``sys.argv[1:]``).
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == [CHILD]:
        return _child(argv[1])
    parser = build_parser()
    options = vars(parser.parse_args(argv))
    report_only, include = options.pop("report_only"), options.pop("include")
    try:
        if include and not report_only:
            raise ValueError("--include tables runs made elsewhere and trains nothing: use it with --report-only")
        settings = BenchSettings(**options).validate()
        written = load_runs(settings.out)
        _check_resumable(written, settings, report_only=report_only)
        extra = included_runs(include, settings)
        if report_only and not [r for r in [*written, *extra] if _chosen(r, settings)]:
            files = ", ".join(str(p) for p in [settings.out, *include])
            raise ValueError(f"--report-only: {files} hold no runs of the tasks, learners and seeds asked")
    except ValueError as exc:
        parser.error(str(exc))
    try:
        runs = written if report_only else run_all(settings)
    except RuntimeError as exc:
        print(f"{PROG}: error: {exc}; the runs before it are in {settings.out}, rerun to go on", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\n{PROG}: interrupted; the finished runs are in {settings.out}, rerun the same command to go on",
              file=sys.stderr)
        return 130
    table = report([*runs, *extra], settings)
    print()
    print(table)
    if settings.report is not None:
        settings.report.parent.mkdir(parents=True, exist_ok=True)
        settings.report.write_text(table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
