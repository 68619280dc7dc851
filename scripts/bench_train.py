"""Training throughput: ipd-zoo's PPO (plain, IPD with 9 action peers, IPD with 9 state peers) against Stable-Baselines3.

Whole training loop, sampling and updates, in env-steps per second, measured side by side in
one process and interleaved in rounds (the ratio per round is what is reported), and the update's
share of each of ours' loops (where a faster step would have to come from). SB3 runs
with its defaults (``MlpPolicy``, 1 env, n_steps 2048, batch 64, 10 epochs) and torch's
default thread count, as a user would run it. The state peers (``metric="state"``, and the kernel
form ``metric="state-kernel"`` in ``sync_kernel``) each carry
a sample of the task's states as large as a member records (:func:`bench_env.state_peers`).
Needs ``pip install -e .[bench]``.

    .venv/bin/python scripts/bench_train.py [--env Hopper-v5] [--steps 20480] [--rounds 3]

``--whole-process`` times what a user waits for instead: ``train_population.py --method ppo
--members 1`` (imports, env creation, training, the final 10-episode evaluation, saving) and a
fresh Python process running SB3's ``PPO("MlpPolicy", env).learn(N)``, each as its own
subprocess, steps per wall-clock second from process start to exit:

    .venv/bin/python scripts/bench_train.py --whole-process [--steps 100000] [--sb3-steps 40960]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from functools import partial
from pathlib import Path

import numpy as np


from bench_env import state_peers  # this folder is on sys.path when a script here runs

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


def run_ours(env_id: str, steps: int, peers: list, seed: int, vectorization: str, metric: str = "l2",
             fast_step: bool = True, hidden: tuple[int, ...] = (64, 64), cores: int = 1) -> tuple[float, float]:
    """Env-steps per second of the whole loop, and the update's share of the loop's time (the rest
    is sampling: the policy's forward passes, the envs, the peers)."""
    cfg = PPOConfig(actor_hidden=hidden, critic_hidden=hidden)
    envs = SocialInfluenceVectorEnv(
        make_vector_task(env_id, cfg.num_envs, vectorization=vectorization, keep_task_info=False, fast_step=fast_step,
                         physics_threads=cores),
        peers,
        # never fires: plain PPO's dynamics plus the peers' cost
        constraint=ConstraintSpec(threshold=0.0, metric=metric),
    )
    ppo = PPO(envs, cfg, total_timesteps=steps, seed=seed, critic_process=cores >= 2)
    t, updating = time.perf_counter(), 0.0
    for _ in range(ppo.num_iterations):
        updating += ppo.train_iteration()["update_time_s"]
    elapsed = time.perf_counter() - t
    ppo.close()
    envs.close()
    return ppo.global_step / elapsed, updating / elapsed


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


ROOT = Path(__file__).resolve().parents[1]

_SB3_PROCESS = """
import sys, gymnasium as gym, torch
from stable_baselines3 import PPO
env_id, steps, seed, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
if threads:
    torch.set_num_threads(threads)
PPO("MlpPolicy", gym.make(env_id), seed=seed, device="cpu").learn(total_timesteps=steps)
"""


def _timed(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
    return time.perf_counter() - t


def process_ours(env_id: str, steps: int, seed: int) -> float:
    """Env-steps per second of a whole ``train_population.py`` run of one plain-PPO member."""
    with tempfile.TemporaryDirectory() as out:
        wall = _timed([sys.executable, "scripts/train_population.py", "--env", env_id, "--method", "ppo",
                       "--members", "1", "--timesteps", str(steps), "--seed", str(seed), "--out", f"{out}/run",
                       "--no-progress"])
    return (steps // 2048 * 2048) / wall


def process_sb3(env_id: str, steps: int, seed: int, threads: int = 0) -> float:
    """Env-steps per second of a fresh process running SB3's PPO with its defaults
    (``threads`` torch threads; 0: torch's default)."""
    return steps / _timed([sys.executable, "-c", _SB3_PROCESS, env_id, str(steps), str(seed), str(threads)])


def whole_process(args: argparse.Namespace) -> None:
    results: dict[str, list[float]] = {"sb3": [], "ours": []}
    for r in range(args.rounds):
        results["sb3"].append(process_sb3(args.env, args.sb3_steps, seed=r, threads=args.sb3_threads))
        results["ours"].append(process_ours(args.env, args.steps, seed=r))
        print(f"round {r}: SB3 {results['sb3'][-1]:.0f} sps, ours {results['ours'][-1]:.0f} sps", flush=True)
    ratios = [o / s for o, s in zip(results["ours"], results["sb3"])]
    print(f"\n# bench_train --whole-process: {args.env}, ours {args.steps} steps (train_population.py, 1 member, "
          f"final evaluation included), SB3 {args.sb3_steps} steps (defaults), {args.rounds} rounds, "
          f"{os.cpu_count()} cores, python {platform.python_version()}, {time.strftime('%Y-%m-%d')}")
    print("| process | env-steps/s (median) | ratio to SB3 |")
    print("|---|---:|---:|")
    threads = f"{args.sb3_threads} torch thread(s)" if args.sb3_threads else "torch's default threads"
    print(f"| Stable-Baselines3 PPO, `learn({args.sb3_steps})`, {threads} | {statistics.median(results['sb3']):.0f} | 1.00 |")
    print(f"| `train_population.py --method ppo --members 1 --timesteps {args.steps}` | "
          f"{statistics.median(results['ours']):.0f} | {statistics.median(ratios):.2f} |")
    print("per-round ratios: " + ", ".join(f"{x:.2f}" for x in ratios))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5", help="Gymnasium task with Box actions")
    parser.add_argument("--steps", type=int, default=20480, help="steps per variant per round (multiple of 2048)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds (medians are reported)")
    parser.add_argument("--peers", type=int, default=9, help="random frozen peers of the IPD variants")
    parser.add_argument("--whole-process", action="store_true",
                        help="time whole processes (train_population.py against a fresh SB3 process)")
    parser.add_argument("--sb3-steps", type=int, default=40960, help="SB3's steps with --whole-process")
    parser.add_argument("--sb3-threads", type=int, default=0,
                        help="SB3's torch threads (0: torch's default, as a user runs it)")
    parser.add_argument("--variants", default=None,
                        help="comma-separated subset of the variants to run (default: all; sb3 is always run)")
    parser.add_argument("--hidden", default="64,64",
                        help="hidden sizes of our actor and critic and of the random peers (which stand for earlier "
                             "members): 64,64 is SB3's size, so the default compares like with like; PPO's default "
                             "is 128,128")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    if args.whole_process:
        whole_process(args)
        return
    import torch

    default_threads = torch.get_num_threads()
    probe = make_vector_task(args.env, 1)
    obs_dim, act_dim = probe.single_observation_space.shape[0], probe.single_action_space.shape[0]
    probe.close()
    hidden = tuple(int(h) for h in args.hidden.split(","))
    peers = random_peers(args.env, obs_dim, act_dim, args.peers, hidden=hidden)
    samples = state_peers(args.env, args.peers, np.random.default_rng(0))
    ours = partial(run_ours, args.env, args.steps, hidden=hidden)
    variants = {
        "sb3": lambda r: run_sb3(args.env, args.steps, seed=r, threads=args.sb3_threads or default_threads),
        "sync": lambda r: ours([], r, "sync"),
        "sync_gym": lambda r: ours([], r, "sync", fast_step=False),
        "sync_2cores": lambda r: ours([], r, "sync", cores=2),
        "sync_ipd_2cores": lambda r: ours(peers, r, "sync", cores=2),
        "split": lambda r: ours([], r, "split"),
        "sync_ipd": lambda r: ours(peers, r, "sync"),
        "split_ipd": lambda r: ours(peers, r, "split"),
        "sync_state": lambda r: ours(samples, r, "sync", metric="state"),
        "split_state": lambda r: ours(samples, r, "split", metric="state"),
        "sync_kernel": lambda r: ours(samples, r, "sync", metric="state-kernel"),
    }
    if args.variants:
        chosen = {"sb3", *args.variants.split(",")}
        unknown = chosen - set(variants)
        if unknown:
            parser.error(f"unknown variants {sorted(unknown)}; known: {', '.join(variants)}")
        variants = {k: v for k, v in variants.items() if k in chosen}
    results: dict[str, list[float]] = {k: [] for k in variants}
    update_share: dict[str, list[float]] = {k: [] for k in variants if k != "sb3"}
    for r in range(args.rounds):
        for name, run in variants.items():
            out = run(r)
            if name == "sb3":
                results[name].append(out)
            else:
                results[name].append(out[0])
                update_share[name].append(out[1])
        print(f"round {r}: " + ", ".join(f"{k} {v[-1]:.0f} sps" for k, v in results.items()), flush=True)

    def ratio(a: str, b: str) -> float:  # median over rounds of the per-round ratio
        return statistics.median(x / y for x, y in zip(results[a], results[b]))

    med = {k: statistics.median(v) for k, v in results.items()}
    print(f"\n# bench_train: {args.env}, hidden {args.hidden}, {args.steps} steps x {args.rounds} rounds, {os.cpu_count()} cores, "
          f"torch {torch.__version__} (SB3 with {args.sb3_threads or default_threads} torch threads, ours with 1), python {platform.python_version()}, "
          f"{time.strftime('%Y-%m-%d')}")
    print("| variant | env-steps/s (median) | ratio to SB3 |")
    print("|---|---:|---:|")
    labels = {
        "sb3": "Stable-Baselines3 PPO (MlpPolicy, 1 env, n_steps 2048, batch 64, 10 epochs)",
        "sync": "ipd-zoo PPO, 8 envs in one process",
        "sync_gym": "ipd-zoo PPO, 8 envs in one process, each stepped through its Gymnasium wrappers (`fast_step=False`)",
        "sync_2cores": "ipd-zoo PPO, 8 envs in one process, on 2 cores (`--cores 2`: physics threads, critic process)",
        "sync_ipd_2cores": f"ipd-zoo IPD, {args.peers} peers, one process, on 2 cores (`--cores 2`)",
        "split": "ipd-zoo PPO, 8 envs split over 2 processes",
        "sync_ipd": f"ipd-zoo IPD, {args.peers} peers, one process",
        "split_ipd": f"ipd-zoo IPD, {args.peers} peers, 2 processes",
        "sync_state": f"ipd-zoo state-IPD, {args.peers} state peers, one process",
        "split_state": f"ipd-zoo state-IPD, {args.peers} state peers, 2 processes",
        "sync_kernel": f"ipd-zoo state-IPD, {args.peers} kernel state peers (`state-kernel`), one process",
    }
    for name, label in labels.items():
        if name in results:
            print(f"| {label} | {med[name]:.0f} | {ratio(name, 'sb3'):.2f} |")
    for mode in ("sync", "split"):
        for kind, what in (("ipd", "action peers"), ("state", "state peers"), ("kernel", "kernel state peers")):
            if mode in results and f"{mode}_{kind}" in results:
                print(f"cost of {args.peers} {what} over plain PPO ({mode}, median of per-round ratios): "
                      f"{100 * (1 - ratio(f'{mode}_{kind}', mode)):.1f}%")
    print("update's share of ours' loop time (median over rounds; the rest is sampling): "
          + ", ".join(f"{k} {100 * statistics.median(v):.0f}%" for k, v in update_share.items()))
    if "sync" in results and "sync_2cores" in results:
        print(f"2 cores over 1 (median of per-round ratios): {ratio('sync_2cores', 'sync'):.2f}x")
    if "sync" in results and "sync_gym" in results:
        print(f"fast locomotion step over Gymnasium's wrappers (median of per-round ratios): {ratio('sync', 'sync_gym'):.2f}x")
    modes = [m for m in ("sync", "split", "sync_2cores") if m in results]
    if modes:
        print(f"speed-up over SB3 (best mode, median of per-round ratios): {max(ratio(m, 'sb3') for m in modes):.2f}x")


if __name__ == "__main__":
    main()
