"""Step cost of the social-influence environment against the plain Gymnasium task.

Measured side by side in one process, interleaved in rounds, so machine noise hits every
variant alike; the ratio to the plain task is the figure that matters. Peers are 32-64 tanh
MLP actors with observation normalisation (the project's frozen format). Only ``step`` is
timed (resets are excluded), with the same random action sequence for every variant.
"9 state peers" are peers judged by ``metric="state"`` (and "9 kernel state peers" by
``metric="state-kernel"``): each carries a sample of 5000 states of the task (the most a member
records), and no peer policy runs. The vector rows are per
env-step, as ratios to Gymnasium's ``SyncVectorEnv`` of 8 copies (each copy through its wrappers);
the fast locomotion step and the social vector envs built on it are what the trainers use.

    .venv/bin/python scripts/bench_env.py [--steps 3000] [--rounds 7] [--tasks Hopper-v5]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
import warnings

import gymnasium as gym
import numpy as np

import ipd_zoo
from ipd_zoo import ConstraintSpec, FrozenMLP, StateSample
from ipd_zoo.peers.states import MAX_STATES

TASKS = ("Hopper-v5", "HalfCheetah-v5")
PEER_COUNTS = (0, 1, 3, 9)


def random_actor(obs_dim: int, act_dim: int, rng: np.random.Generator) -> FrozenMLP:
    sizes = (obs_dim, 32, 64, act_dim)
    weights = [rng.normal(size=(a, b)) / np.sqrt(a) for a, b in zip(sizes[:-1], sizes[1:])]
    return FrozenMLP(
        weights,
        [0.1 * rng.normal(size=b) for b in sizes[1:]],
        ("tanh", "tanh", "tanh"),
        obs_mean=0.1 * rng.normal(size=obs_dim),
        obs_std=1.0 + rng.random(obs_dim),
        obs_clip=10.0,
    )


def random_action_states(task: str, count: int, size: int, rng: np.random.Generator,
                         seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` samples of ``size`` states of the task under random actions: observations and time steps."""
    env = gym.make(task)
    obs, _ = env.reset(seed=seed)
    visited, steps, t = [], [], 0
    while len(visited) < count * size:
        visited.append(obs)
        steps.append(t)
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        t += 1
        if terminated or truncated:
            obs, _ = env.reset()
            t = 0
    env.close()
    visited, steps = np.array(visited), np.array(steps)
    return [(visited[j::count][:size], steps[j::count][:size]) for j in range(count)]


def state_peers(task: str, count: int, rng: np.random.Generator) -> list[StateSample]:
    """``count`` samples of the task's states (random actions), as many states as a member records."""
    return [StateSample(obs, steps) for obs, steps in random_action_states(task, count, MAX_STATES, rng)]


def thin(sample: StateSample, size: int) -> StateSample:
    """``size`` of the sample's states, evenly spaced."""
    if not 2 <= size <= len(sample):
        raise SystemExit(f"--state-sizes: {size} is not between 2 and the sample's {len(sample)} states")
    keep = np.linspace(0, len(sample) - 1, size).astype(np.int64)
    return StateSample(sample.obs[keep], sample.steps[keep])


def time_plain(env: gym.Env, actions: np.ndarray, seed: int) -> float:
    env.reset(seed=seed)
    total = 0.0
    for a in actions:
        t = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(a)
        total += time.perf_counter() - t
        if terminated or truncated:
            env.reset()
    return total / len(actions)


def time_social(env: ipd_zoo.SocialInfluenceEnv, actions: np.ndarray, seed: int) -> float:
    env.reset(seed=seed)
    total = 0.0
    for a in actions:
        step = {"learner": a}
        t = time.perf_counter()
        env.step(step, deterministic_action=a)
        total += time.perf_counter() - t
        if not env.agents:
            env.reset()
    return total / len(actions)


def time_vector(envs, actions: np.ndarray, seed: int, social: bool) -> float:
    """Per env-step time of a K-copy vector env (autoreset inside the timed step, as in training)."""
    envs.reset(seed=seed)
    k = envs.num_envs
    batch = np.broadcast_to(actions[: len(actions) // k * k].reshape(-1, k, actions.shape[1]), (len(actions) // k, k, actions.shape[1]))
    t = time.perf_counter()
    for a in batch:
        if social:
            envs.step(a, deterministic_actions=a)
        else:
            envs.step(a)
    return (time.perf_counter() - t) / (len(batch) * k)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=3000, help="timed steps per variant per round")
    parser.add_argument("--rounds", type=int, default=7, help="interleaved rounds (the median is reported)")
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), help="tasks to time")
    parser.add_argument("--state-sizes", type=int, nargs="+", default=[MAX_STATES],
                        help="states per peer for the ParallelEnv's state peers, each a variant (the samples "
                             "thinned evenly; the scan's cost grows with it)")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    rng = np.random.default_rng(0)
    print(f"# bench_env: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}, numpy {np.__version__}, {time.strftime('%Y-%m-%d')}")
    print(f"# {args.steps} steps x {args.rounds} rounds, median per-step time; ratio = social / plain\n")
    print("| task | variant | us/step | ratio to plain |")
    print("|---|---|---:|---:|")
    for task in args.tasks:
        plain = gym.make(task)
        obs_dim = plain.observation_space.shape[0]
        act_dim = plain.action_space.shape[0]
        actors = [random_actor(obs_dim, act_dim, rng) for _ in range(max(PEER_COUNTS))]
        variants = {"plain gymnasium": None}
        for m in PEER_COUNTS:
            variants[f"ParallelEnv, {m} peers"] = ipd_zoo.parallel_env(task, actors[:m], threshold=0.1 if m else None)
        samples = state_peers(task, 9, rng)
        state_spec = ConstraintSpec(threshold=0.1, metric="state")
        for size in args.state_sizes:
            thinned = [thin(sample, size) for sample in samples]
            variants[f"ParallelEnv, 9 state peers of {size} states"] = ipd_zoo.parallel_env(task, thinned, constraint=state_spec)
        kernel_spec = ConstraintSpec(threshold=0.1, metric="state-kernel")
        variants["ParallelEnv, 9 kernel state peers"] = ipd_zoo.parallel_env(task, samples, constraint=kernel_spec)
        actions = rng.uniform(-1, 1, size=(args.steps, act_dim)).astype(np.float32)
        times: dict[str, list[float]] = {name: [] for name in variants}
        for r in range(args.rounds):
            for name, env in variants.items():
                if env is None:
                    times[name].append(time_plain(plain, actions, seed=r))
                else:
                    times[name].append(time_social(env, actions, seed=r))
        for name, ts in times.items():
            med = statistics.median(ts)
            # ratio: median over rounds of the per-round ratio (both measured in the same round)
            ratio = statistics.median(t / p for t, p in zip(ts, times["plain gymnasium"]))
            print(f"| {task} | {name} | {med * 1e6:.1f} | {ratio:.3f} |")
        for env in variants.values():
            if env is not None:
                env.close()
        plain.close()
        # The trainers' batched path: K copies, one peer evaluation per step for all of them.
        k = 8
        vec = {
            # The base of the ratios: Gymnasium's SyncVectorEnv, each copy through its wrappers.
            f"SyncVectorEnv, {k} copies": (ipd_zoo.make_vector_task(task, k, keep_task_info=False, fast_step=False),
                                           False),
            f"the fast locomotion step, {k} copies": (ipd_zoo.make_vector_task(task, k, keep_task_info=False), False),
            f"SocialInfluenceVectorEnv, {k} copies, 9 peers": (
                ipd_zoo.SocialInfluenceVectorEnv(
                    ipd_zoo.make_vector_task(task, k, keep_task_info=False), actors[:9], threshold=0.1
                ),
                True,
            ),
            f"SocialInfluenceVectorEnv, {k} copies, 9 state peers": (
                ipd_zoo.SocialInfluenceVectorEnv(
                    ipd_zoo.make_vector_task(task, k, keep_task_info=False), samples, constraint=state_spec
                ),
                True,
            ),
            f"SocialInfluenceVectorEnv, {k} copies, 9 kernel state peers": (
                ipd_zoo.SocialInfluenceVectorEnv(
                    ipd_zoo.make_vector_task(task, k, keep_task_info=False), samples, constraint=kernel_spec
                ),
                True,
            ),
        }
        vtimes: dict[str, list[float]] = {name: [] for name in vec}
        for r in range(args.rounds):
            for name, (envs, social) in vec.items():
                vtimes[name].append(time_vector(envs, actions, seed=r, social=social))
        names = list(vec)
        for name in names:
            ratio = statistics.median(t / p for t, p in zip(vtimes[name], vtimes[names[0]]))
            print(f"| {task} | {name} (per env-step) | {statistics.median(vtimes[name]) * 1e6:.1f} | {ratio:.3f} |")
        for envs, _ in vec.values():
            envs.close()


if __name__ == "__main__":
    main()
