"""Train the learner with RLlib's PPO (new API stack) among frozen peers held by the env.

    .venv/bin/python examples/rllib_learner.py --timesteps 4000 --seed 0

RLlib trains every agent it sees, so the env is used in its learner-only view
(``parallel_env(..., peers_as_agents=False)``): the only agent is ``"learner"``, the frozen
peers live inside and report through ``infos["learner"]["peers"]``. The env is wrapped in
RLlib's ``ParallelPettingZooEnv`` and sampled in-process (``num_env_runners=0``). RLlib sends
the env a *sampled* action; the deterministic action the constraint needs is given by
``set_learner_policy``: the env runner's own RLModule, its distribution made deterministic
(the Gaussian's mean), mapped to the action space as RLlib maps actions (unsquash or clip).

Prints what it measured: episodes and how they ended, and the largest gap between a reported
peer distance and the distance recomputed from the deterministic action.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from interop_check import (  # noqa: E402
    ExampleArgs,
    InteropReport,
    MuRecorder,
    one_torch_thread,
    parse_example_args,
    StepRecord,
    summarize,
    torch_peer,
)

import ipd_zoo  # noqa: E402

ENV_NAME = "ipd_zoo_learner_only"


Args = ExampleArgs  # the shared settings: --task, --timesteps, --seed, ...


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """Parse the command line into :class:`Args` (one ``--flag`` per field).

    :param argv: arguments (default ``sys.argv[1:]``)
    """
    return parse_example_args(Args, __doc__, argv)


def _deterministic_policy(algo: Any, action_space: Any) -> Any:
    """``fn(obs) -> deterministic action`` of the env runner's current learner module."""
    from ray.rllib.core.columns import Columns
    from ray.rllib.utils.spaces.space_utils import clip_action, unsquash_action

    config = algo.config

    def fn(obs: np.ndarray) -> np.ndarray:
        module = algo.env_runner.module["learner"]  # refreshed in place after every update
        with torch.no_grad():
            out = module.forward_inference({Columns.OBS: torch.as_tensor(obs, dtype=torch.float32)[None]})
            dist = module.get_inference_action_dist_cls().from_logits(out[Columns.ACTION_DIST_INPUTS])
            action = dist.to_deterministic().sample()[0].numpy()
        # The same mapping RLlib's module-to-env connector applies to the sampled action.
        if config.normalize_actions:
            return unsquash_action(action, action_space)
        return clip_action(action, action_space) if config.clip_actions else action

    return fn


def _train_and_check(args: Args) -> InteropReport:
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    torch.manual_seed(args.seed)
    probe = ipd_zoo.parallel_env(args.task)
    obs_dim, act_dim = probe.obs_dim, probe.act_dim
    action_space = probe.action_space("learner")
    probe.close()
    peers = [torch_peer(obs_dim, act_dim, seed=1000 * args.seed + j) for j in range(args.num_peers)]

    def make_env(_config: Any) -> ParallelPettingZooEnv:
        # "executed" until the module exists; set_learner_policy replaces it before training.
        inner = ipd_zoo.parallel_env(
            args.task,
            peers,
            constraint=ipd_zoo.ConstraintSpec(threshold=args.threshold, start_step=args.start_step),
            max_cycles=args.max_cycles,
            peers_as_agents=False,
            learner_policy="executed",
        )
        return ParallelPettingZooEnv(inner)

    register_env(ENV_NAME, make_env)
    records: list[StepRecord] = []

    def on_episode_step(*, episode: Any, **_: Any) -> None:
        info = episode.get_infos(-1)["learner"]
        peers_info = info["peers"]
        records.append(
            StepRecord(
                peer_distance=peers_info["distance"],
                peer_action=peers_info["action"],
                terminated=bool(episode.get_terminateds()["learner"]),
                truncated=bool(episode.get_truncateds()["learner"]),
                constraint_terminated=bool(info["constraint_terminated"]),
                task_terminated=bool(info["task_terminated"]),
            )
        )

    started_ray = not ray.is_initialized()
    if started_ray:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    try:
        minibatch = max(args.batch_size // 4, 1)
        config = (
            PPOConfig()
            .environment(ENV_NAME)
            .env_runners(num_env_runners=0, num_envs_per_env_runner=1, rollout_fragment_length=args.batch_size)
            .learners(num_learners=0)
            .training(train_batch_size_per_learner=args.batch_size, minibatch_size=minibatch, num_epochs=4, lr=3e-4)
            .rl_module(model_config={"fcnet_hiddens": [64, 64]})
            .multi_agent(
                policies={"learner"},
                policy_mapping_fn=lambda agent_id, *_, **__: "learner",
                policies_to_train=["learner"],
            )
            .callbacks(on_episode_step=on_episode_step)
            .debugging(seed=args.seed)
        )
        algo = config.build_algo()
        recorder = MuRecorder(_deterministic_policy(algo, action_space))
        for sub_env in algo.env_runner.env.envs:
            sub_env.unwrapped.par_env.unwrapped.set_learner_policy(recorder)
        returns = []
        while len(recorder.actions) < args.timesteps:
            result = algo.train()
            returns.append(float(result["env_runners"].get("episode_return_mean", np.nan)))
        algo.stop()
    finally:
        if started_ray:
            ray.shutdown()
    report = summarize("rllib", recorder, records, peers, max_cycles=args.max_cycles)
    report.extra["episode_return_mean per iteration"] = [round(r, 1) for r in returns]
    return report


def main(args: Args) -> InteropReport:
    """Train for ``args.timesteps`` env steps and check what RLlib reported.

    :param args: settings
    :return: the measured :class:`~interop_check.InteropReport`
    """
    with one_torch_thread():
        return _train_and_check(args)


if __name__ == "__main__":
    for line in main(parse_args()).lines():
        print(line)
