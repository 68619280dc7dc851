"""Training throughput: ipd-zoo's PPO (plain and IPD with 9 peers) against Stable-Baselines3.

Whole training loop, sampling and updates, in env-steps per second, measured side by side in
one process and interleaved in rounds (the ratio per round is what is reported). SB3 runs
with its defaults (``MlpPolicy``, 1 env, n_steps 2048, batch 64, 10 epochs) and torch's
default thread count, as a user would run it. Needs ``pip install -e .[bench]``.

    .venv/bin/python scripts/bench_train.py [--env Hopper-v5] [--steps 20480] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time
import warnings

import numpy as np


from agents import PPO, PPOConfig
from ipd_zoo import FrozenMLP, SocialInfluenceVectorEnv, make_vector_task
from ipd_zoo.core.constraint import ConstraintSpec


def observation_stats(env_id: str, steps: int = 2000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std of the task's observations under random actions (what a trained peer carries)."""
    import gymnasium as gym

    env = gym.make(env_id)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    seen = [obs]
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset()
        seen.append(obs)
    env.close()
    seen = np.asarray(seen)
    return seen.mean(0), seen.std(0) + 1e-3


def random_peers(env_id: str, obs_dim: int, act_dim: int, count: int, hidden=(64, 64), seed: int = 0) -> list[FrozenMLP]:
    """Random 64-64 tanh actors with realistic normalisation statistics (clipping at 10 std)."""
    rng = np.random.default_rng(seed)
    mean, std = observation_stats(env_id, seed=seed)
    sizes = (obs_dim, *hidden, act_dim)
    return [
        FrozenMLP(
            [rng.normal(size=(a, b)) / np.sqrt(a) for a, b in zip(sizes[:-1], sizes[1:])],
            [np.zeros(b) for b in sizes[1:]],
            ["tanh"] * (len(sizes) - 1),
            obs_mean=mean,
            obs_std=std,
            obs_clip=10.0,
        )
        for _ in range(count)
    ]


def run_ours(env_id: str, steps: int, peers: list, seed: int, vectorization: str) -> float:
    cfg = PPOConfig()
    envs = SocialInfluenceVectorEnv(
        make_vector_task(env_id, cfg.num_envs, vectorization=vectorization, keep_task_info=False),
        peers,
        constraint=ConstraintSpec(threshold=0.0),  # never fires: plain PPO's dynamics plus the peers' cost
    )
    ppo = PPO(envs, cfg, total_timesteps=steps, seed=seed)
    t = time.perf_counter()
    for _ in range(ppo.num_iterations):
        ppo.train_iteration()
    elapsed = time.perf_counter() - t
    envs.close()
    return ppo.global_step / elapsed


def run_sb3(env_id: str, steps: int, seed: int, threads: int) -> float:
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO as SB3PPO

    torch.set_num_threads(threads)  # our PPO sets 1 thread; SB3 runs as a user would run it

    model = SB3PPO("MlpPolicy", gym.make(env_id), n_steps=2048, batch_size=64, n_epochs=10, seed=seed, device="cpu")
    t = time.perf_counter()
    model.learn(total_timesteps=steps)
    elapsed = time.perf_counter() - t
    model.env.close()
    return model.num_timesteps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5", help="Gymnasium task with Box actions")
    parser.add_argument("--steps", type=int, default=20480, help="steps per variant per round (multiple of 2048)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (medians are reported)")
    parser.add_argument("--peers", type=int, default=9, help="random frozen peers of the IPD variants")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    import torch

    default_threads = torch.get_num_threads()
    probe = make_vector_task(args.env, 1)
    obs_dim, act_dim = probe.single_observation_space.shape[0], probe.single_action_space.shape[0]
    probe.close()
    peers = random_peers(args.env, obs_dim, act_dim, args.peers)
    variants = {
        "sb3": lambda r: run_sb3(args.env, args.steps, seed=r, threads=default_threads),
        "sync": lambda r: run_ours(args.env, args.steps, [], r, "sync"),
        "split": lambda r: run_ours(args.env, args.steps, [], r, "split"),
        "sync_ipd": lambda r: run_ours(args.env, args.steps, peers, r, "sync"),
        "split_ipd": lambda r: run_ours(args.env, args.steps, peers, r, "split"),
    }
    results: dict[str, list[float]] = {k: [] for k in variants}
    for r in range(args.rounds):
        for name, run in variants.items():
            results[name].append(run(r))
        print(f"round {r}: " + ", ".join(f"{k} {v[-1]:.0f} sps" for k, v in results.items()), flush=True)

    def ratio(a: str, b: str) -> float:  # median over rounds of the per-round ratio
        return statistics.median(x / y for x, y in zip(results[a], results[b]))

    med = {k: statistics.median(v) for k, v in results.items()}
    print(f"\n# bench_train: {args.env}, {args.steps} steps x {args.rounds} rounds, {os.cpu_count()} cores, "
          f"torch {torch.__version__} (SB3 with torch's default {default_threads} threads, ours with 1), python {platform.python_version()}, "
          f"{time.strftime('%Y-%m-%d')}")
    print("| variant | env-steps/s (median) | ratio to SB3 |")
    print("|---|---:|---:|")
    labels = {
        "sb3": "Stable-Baselines3 PPO (MlpPolicy, 1 env, n_steps 2048, batch 64, 10 epochs)",
        "sync": "ipd-zoo PPO, 8 envs in one process",
        "split": "ipd-zoo PPO, 8 envs split over 2 processes",
        "sync_ipd": f"ipd-zoo IPD, {args.peers} peers, one process",
        "split_ipd": f"ipd-zoo IPD, {args.peers} peers, 2 processes",
    }
    for name, label in labels.items():
        print(f"| {label} | {med[name]:.0f} | {ratio(name, 'sb3'):.2f} |")
    for mode in ("sync", "split"):
        print(f"cost of {args.peers} peers over plain PPO ({mode}, median of per-round ratios): "
              f"{100 * (1 - ratio(mode + '_ipd', mode)):.1f}%")
    print(f"speed-up over SB3 (best mode, median of per-round ratios): {max(ratio('sync', 'sb3'), ratio('split', 'sb3')):.2f}x")


if __name__ == "__main__":
    main()
