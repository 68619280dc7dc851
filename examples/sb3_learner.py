"""Train a Stable-Baselines3 PPO learner against frozen peers through the single-agent view.

    .venv/bin/python examples/sb3_learner.py --peers-from runs/hopper-ipd/population --timesteps 50000

The peers live inside the Gymnasium env (``gymnasium.make("ipd_zoo/Hopper-v5", peers=...)``,
here through SB3's ``make_vec_env``), so SB3 sees an ordinary single-agent task whose
episodes end early when the learner acts like a peer. The deterministic action the constraint
compares is the model's own ``predict(obs, deterministic=True)``, given to the env with
``set_learner_policy`` once the model exists. Time limits stay truncations (SB3 marks them
``TimeLimit.truncated`` and bootstraps them), unlike SuperSuit's vector wrapper, which folds
them into ``done``. Without ``--peers-from`` seeded random peers are used, to show the mechanics.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from interop_check import (  # noqa: E402
    InteropReport,
    MuRecorder,
    one_torch_thread,
    parse_example_args,
    StepRecord,
    summarize,
    torch_peer,
)

import ipd_zoo  # noqa: E402  (registers the ipd_zoo/<task> ids)


@dataclass
class Args:
    """Command-line settings (``--timesteps`` etc.)."""

    task: str = "Hopper-v5"
    peers_from: str | None = None
    timesteps: int = 4096
    seed: int = 0
    num_peers: int = 2
    threshold: float = 0.6
    start_step: int = 20
    max_cycles: int | None = None
    n_steps: int = 1024


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """Parse the command line into :class:`Args` (one ``--flag`` per field).

    :param argv: arguments (default ``sys.argv[1:]``)
    """
    return parse_example_args(Args, __doc__, argv)


def _peers(args: Args) -> list[Any]:
    if args.peers_from:
        return ipd_zoo.Population(args.peers_from, create=False).peers()
    probe = gym.make(args.task)
    obs_dim, act_dim = probe.observation_space.shape[0], probe.action_space.shape[0]
    probe.close()
    return [torch_peer(obs_dim, act_dim, seed=1000 * args.seed + j) for j in range(args.num_peers)]


def _train_and_check(args: Args) -> InteropReport:
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    peers = _peers(args)
    vec = make_vec_env(
        f"ipd_zoo/{args.task}",
        n_envs=1,
        seed=args.seed,
        env_kwargs=dict(
            peers=peers,
            constraint=ipd_zoo.ConstraintSpec(threshold=args.threshold, start_step=args.start_step),
            max_cycles=args.max_cycles,
        ),
    )
    model = PPO("MlpPolicy", vec, n_steps=args.n_steps, batch_size=64, seed=args.seed, verbose=0)
    recorder = MuRecorder(lambda obs: model.predict(obs, deterministic=True)[0])
    vec.envs[0].unwrapped.set_learner_policy(recorder)

    records: list[StepRecord] = []

    class Recorder(BaseCallback):
        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"]):
                truncated = bool(info.get("TimeLimit.truncated", False))  # SB3: truncated and not terminated
                records.append(
                    StepRecord(
                        peer_distance=info["peers"]["distance"],
                        peer_action=info["peers"]["action"],
                        terminated=bool(done) and not truncated,
                        truncated=truncated,
                        constraint_terminated=bool(info["constraint_terminated"]),
                        task_terminated=bool(info["task_terminated"]),
                    )
                )
            return True

    model.learn(total_timesteps=args.timesteps, callback=Recorder())
    report = summarize("sb3", recorder, records, peers, max_cycles=args.max_cycles)
    obs, _ = vec.envs[0].unwrapped.reset(seed=args.seed + 1)
    report.extra["deterministic action on a fresh state"] = np.round(model.predict(obs, deterministic=True)[0], 3).tolist()
    return report


def main(args: Args) -> InteropReport:
    """Train for ``args.timesteps`` env steps and check what SB3 saw.

    :param args: settings
    :return: the measured :class:`~interop_check.InteropReport`
    """
    with one_torch_thread():
        return _train_and_check(args)


if __name__ == "__main__":
    for line in main(parse_args()).lines():
        print(line)
