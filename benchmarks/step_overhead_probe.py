"""Where a Hopper vector step's time goes (RESULTS 6q): Gymnasium's SyncVectorEnv against the
fast locomotion step and against MuJoCo's physics alone, and two threads stepping the physics.

Interleaved rounds of the same random actions on 8 copies, microseconds per env-step; then the
wall time of 3000 physics steps on each of two copies, one after the other and in two threads
(MuJoCo releases the GIL during ``mj_step``).

    .venv/bin/python benchmarks/step_overhead_probe.py [--rounds 5] [--steps 2000]
"""

from __future__ import annotations

import argparse
import threading
import time
import warnings

import gymnasium as gym
import mujoco
import numpy as np

from ipd_zoo.envs.vector import make_vector_task


def per_env_step(envs, actions: np.ndarray) -> float:
    envs.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        envs.step(a)
    return (time.perf_counter() - start) / actions.size * actions.shape[-1] * 1e6


def physics_alone(copies: list, steps: int) -> float:
    """MuJoCo's step and mj_rnePostConstraint alone, per env-step (resets when a copy falls)."""
    start = time.perf_counter()
    for _ in range(steps):
        for env in copies:
            mujoco.mj_step(env.model, env.data, nstep=env.frame_skip)
            mujoco.mj_rnePostConstraint(env.model, env.data)
            if env.data.qpos[1] < 0.7:
                env.reset()
    return (time.perf_counter() - start) / (steps * len(copies)) * 1e6


def run_physics(env, steps: int) -> None:
    for _ in range(steps):
        mujoco.mj_step(env.model, env.data, nstep=env.frame_skip)
        if env.data.qpos[1] < 0.7:
            env.reset()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    gym_step = make_vector_task("Hopper-v5", 8, keep_task_info=False, fast_step=False)
    fast = make_vector_task("Hopper-v5", 8, keep_task_info=False)
    copies = [gym.make("Hopper-v5").unwrapped for _ in range(8)]
    for i, env in enumerate(copies):
        env.reset(seed=i)
    actions = np.random.default_rng(1).uniform(-1, 1, (args.steps, 8, 3)).astype(np.float32)
    print("| round | SyncVectorEnv (us/env-step) | fast step | MuJoCo alone |")
    print("|---:|---:|---:|---:|")
    for r in range(args.rounds):
        print(f"| {r} | {per_env_step(gym_step, actions):.1f} | {per_env_step(fast, actions):.1f} | "
              f"{physics_alone(copies, args.steps):.1f} |", flush=True)
    pair = copies[:2]
    print("\n| round | two copies one after the other (s) | in two threads (s) | ratio |")
    print("|---:|---:|---:|---:|")
    for r in range(3):
        start = time.perf_counter()
        for env in pair:
            run_physics(env, 3000)
        serial = time.perf_counter() - start
        threads = [threading.Thread(target=run_physics, args=(env, 3000)) for env in pair]
        start = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        parallel = time.perf_counter() - start
        print(f"| {r} | {serial:.3f} | {parallel:.3f} | {serial / parallel:.2f} |", flush=True)


if __name__ == "__main__":
    main()
