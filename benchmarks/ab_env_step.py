"""The env's per-step cost at two commits, measured side by side in one process.

A refactor of the step path must not slow it down, and on a shared 2-core machine two
separate benchmark runs differ by more than the effect sought. This loads the environment
package of an older checkout under another name (``ipd_zoo_old``), builds the same variants
from both (ParallelEnv without peers, with 9 peers and with 9 state peers of 5000 states each, the
vector env with 8 copies and 9 peers), and times them interleaved in rounds on the same actions;
the figure is the median over rounds of new / old.

Before timing, both packages run the same episodes (every view, every constraint rule, the
action metrics and the state metric, peers that clip and peers that do not) and every returned
object is compared bit for bit, so a speed-up that changes a result is caught (``--check-steps 0``
skips this).

    git worktree add /tmp/base <commit>
    .venv/bin/python benchmarks/ab_env_step.py --old-tree /tmp/base [--steps 3000] [--rounds 7]
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import shutil
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

import ipd_zoo

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
from bench_env import random_action_states  # noqa: E402

TASKS = ("Hopper-v5", "HalfCheetah-v5")


def load_old_package(tree: Path) -> object:
    """The old checkout's ``ipd_zoo``, copied and renamed ``ipd_zoo_old`` so both can be imported."""
    source = tree / "ipd_zoo"
    if not (source / "__init__.py").exists():
        raise SystemExit(f"ab_env_step: error: {tree} holds no ipd_zoo package")
    target = Path(tempfile.mkdtemp(prefix="ab_env_")) / "ipd_zoo_old"
    shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__"))
    for path in target.rglob("*.py"):  # absolute self-imports, if any, point at the copy
        text = path.read_text()
        path.write_text(re.sub(r"\bipd_zoo\b(?=[.\s])", "ipd_zoo_old", text))
    sys.path.insert(0, str(target.parent))
    return importlib.import_module("ipd_zoo_old")


def random_actor(pkg, obs_dim: int, act_dim: int, seed: int, obs_clip: float = 10.0):
    rng = np.random.default_rng(seed)
    sizes = (obs_dim, 32, 64, act_dim)
    weights = [rng.normal(size=(a, b)) / np.sqrt(a) for a, b in zip(sizes[:-1], sizes[1:])]
    biases = [0.1 * rng.normal(size=b) for b in sizes[1:]]
    return pkg.FrozenMLP(
        weights, biases, ("tanh",) * 3,
        obs_mean=0.1 * rng.normal(size=obs_dim), obs_std=1.0 + rng.random(obs_dim), obs_clip=obs_clip,
    )


def task_states(task: str, count: int, size: int = 5000) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` samples of ``size`` states of the task (random actions): observations and time steps."""
    return random_action_states(task, count, size, np.random.default_rng(2), seed=2)


def state_peers(pkg, samples: list[tuple[np.ndarray, np.ndarray]]) -> list:
    """The samples as the package's own state samples (peers judged by ``metric="state"``)."""
    return [pkg.StateSample(obs, steps) for obs, steps in samples]


def first_difference(a: Any, b: Any, where: str = "") -> str | None:
    """Where ``a`` and ``b`` differ (types, keys, shapes, dtypes or any bit), or ``None``."""
    if type(a) is not type(b):
        return f"{where}: {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, dict):
        if list(a) != list(b):
            return f"{where}: keys {list(a)} vs {list(b)}"
        for key in a:
            found = first_difference(a[key], b[key], f"{where}[{key!r}]")
            if found:
                return found
        return None
    if isinstance(a, (tuple, list)):
        if len(a) != len(b):
            return f"{where}: length {len(a)} vs {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            found = first_difference(x, y, f"{where}[{i}]")
            if found:
                return found
        return None
    if isinstance(a, np.ndarray):
        if a.shape != b.shape or a.dtype != b.dtype:
            return f"{where}: {a.shape} {a.dtype} vs {b.shape} {b.dtype}"
        if a.dtype == object:
            return first_difference(a.tolist(), b.tolist(), where)
        return None if a.tobytes() == b.tobytes() else f"{where}: {a} vs {b}"
    if isinstance(a, float):
        return None if np.float64(a).tobytes() == np.float64(b).tobytes() else f"{where}: {a!r} vs {b!r}"
    return None if a == b else f"{where}: {a!r} vs {b!r}"


CHECKED_SPECS = (
    dict(threshold=0.1),
    dict(threshold=2.0, constraint="average", metric="l1", start_step=5),
    dict(threshold=1.5, constraint="instant", vote_rule="majority", start_step=3),
    dict(threshold=3.0, bound=0.5, vote_rule=2, enforce=False),
    dict(threshold=0.6, bound=5.0, metric="state"),
)


def check_same(old, task: str, obs_dim: int, act_dim: int, steps: int) -> int:
    """Run both packages on the same inputs and compare every output; return the steps compared.

    :raises SystemExit: naming the first output that differs.
    """
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, size=(steps, 8, act_dim)).astype(np.float32)
    mus = np.clip(actions + rng.normal(scale=0.3, size=actions.shape), -1, 1)
    compared = 0
    samples = task_states(task, 9, 500)
    for n, spec in enumerate(CHECKED_SPECS):
        clip = (10.0, 0.5)[n % 2]  # tight windows make the peers clip (the exact path)
        envs = {}
        for name, pkg in (("old", old), ("new", ipd_zoo)):
            if spec.get("metric") == "state":
                peers = state_peers(pkg, samples)
            else:
                peers = [random_actor(pkg, obs_dim, act_dim, seed, clip) for seed in range(9)]
            settings = {("rule" if k == "constraint" else k): v for k, v in spec.items()}
            as_spec = dict(constraint=pkg.ConstraintSpec(**settings))  # both packages take a spec
            envs[name] = (
                pkg.parallel_env(task, peers, **as_spec),
                pkg.parallel_env(task, peers[:3], peers_as_agents=False, **as_spec),
                pkg.SocialInfluenceVectorEnv(pkg.make_vector_task(task, 8), peers, **as_spec),
            )
        for view in range(3):
            outputs = {}
            for name in ("old", "new"):
                env, out = envs[name][view], []
                out.append(env.reset(seed=n))
                for t in range(steps):
                    if view == 2:
                        out.append(env.step(actions[t], mus[t]))
                        continue
                    out.append(env.step({"learner": actions[t, 0]}, deterministic_action=mus[t, 0]))
                    if not env.agents:
                        out.append(env.reset())
                env.close()
                outputs[name] = out
            found = first_difference(outputs["old"], outputs["new"])
            if found:
                raise SystemExit(f"ab_env_step: {task}, {spec}, view {view}: old and new differ at {found}")
            compared += steps
    return compared


def time_parallel(env, actions: np.ndarray, seed: int) -> float:
    env.reset(seed=seed)
    total = 0.0
    for a in actions:
        t = time.perf_counter()
        env.step({"learner": a}, deterministic_action=a)
        total += time.perf_counter() - t
        if not env.agents:
            env.reset()
    return total / len(actions)


def time_vector(envs, actions: np.ndarray, seed: int) -> float:
    envs.reset(seed=seed)
    k = envs.num_envs
    batches = actions[: len(actions) // k * k].reshape(-1, k, actions.shape[1])
    t = time.perf_counter()
    for a in batches:
        envs.step(a, a)
    return (time.perf_counter() - t) / (len(batches) * k)


def variants(pkg, task: str, act_dim: int, obs_dim: int, samples: list[tuple[np.ndarray, np.ndarray]]):
    peers = [random_actor(pkg, obs_dim, act_dim, seed) for seed in range(9)]
    alone = pkg.parallel_env(task)
    par = pkg.parallel_env(task, peers, threshold=0.1)
    by_state = pkg.parallel_env(task, state_peers(pkg, samples), constraint=pkg.ConstraintSpec(threshold=0.1, metric="state"))
    vec = pkg.SocialInfluenceVectorEnv(pkg.make_vector_task(task, 8, keep_task_info=False), peers, threshold=0.1)
    return {"ParallelEnv, no peers": (alone, time_parallel), "ParallelEnv, 9 peers": (par, time_parallel),
            "ParallelEnv, 9 state peers": (by_state, time_parallel), "vector env, 8 copies, 9 peers": (vec, time_vector)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--old-tree", type=Path, required=True, help="checkout of the older commit")
    parser.add_argument("--steps", type=int, default=3000, help="timed steps per variant per round")
    parser.add_argument("--rounds", type=int, default=7, help="interleaved rounds (medians are reported)")
    parser.add_argument(
        "--check-steps", type=int, default=300, help="steps per view and setting compared bit for bit first (0: skip)"
    )
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    old = load_old_package(args.old_tree)
    if args.check_steps > 0:
        for task in TASKS:
            probe = ipd_zoo.parallel_env(task)
            compared = check_same(old, task, probe.obs_dim, probe.act_dim, args.check_steps)
            probe.close()
            print(f"# {task}: old and new outputs identical bit for bit over {compared} steps "
                  f"({len(CHECKED_SPECS)} settings x 3 views)")
    print(f"# ab_env_step: {os.cpu_count()} cores, numpy {np.__version__}, {time.strftime('%Y-%m-%d %H:%M')}")
    print("| task | variant | old us/step | new us/step | new / old |")
    print("|---|---|---:|---:|---:|")
    rng = np.random.default_rng(0)
    for task in TASKS:
        probe = ipd_zoo.parallel_env(task)
        obs_dim, act_dim = probe.obs_dim, probe.act_dim
        probe.close()
        actions = rng.uniform(-1, 1, size=(args.steps, act_dim)).astype(np.float32)
        samples = task_states(task, 9)
        both = {"old": variants(old, task, act_dim, obs_dim, samples),
                "new": variants(ipd_zoo, task, act_dim, obs_dim, samples)}
        for name in both["new"]:
            times = {"old": [], "new": []}
            for r in range(args.rounds):
                for side in ("old", "new") if r % 2 == 0 else ("new", "old"):  # alternate who goes first
                    env, timer = both[side][name]
                    times[side].append(timer(env, actions, seed=r))
            ratio = statistics.median(n / o for n, o in zip(times["new"], times["old"]))
            print(f"| {task} | {name} | {statistics.median(times['old']) * 1e6:.1f} | "
                  f"{statistics.median(times['new']) * 1e6:.1f} | {ratio:.3f} |")
        for side in both.values():
            for env, _ in side.values():
                env.close()


if __name__ == "__main__":
    main()
