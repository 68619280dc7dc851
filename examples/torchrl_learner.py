"""Train the learner with TorchRL's PPO among frozen peers, through ``PettingZooWrapper``.

    .venv/bin/python examples/torchrl_learner.py --timesteps 4000 --seed 0

The ParallelEnv is wrapped with ``group_map={"learner": ["learner"], "peers": [...]}``: TorchRL
keeps each group's data apart, so the PPO loss reads ``("learner", ...)`` keys only and the peer
group is never trained. TorchRL sends an action for every agent in the map; the env ignores the
actions of peers it holds, so the peers' "policy" here writes zeros. The peers' reports arrive
as ``("next", "peers", "info", "distance" | "action" | ...)`` - the reason for this view
rather than the learner-only one, whose nested ``infos["learner"]["peers"]`` dict TorchRL
cannot turn into a spec (``RuntimeError: Could not infer dtype of dict`` in the wrapper). The learner's deterministic action (the TanhNormal's mode) reaches the
env through ``set_learner_policy``.

Prints what it measured: episodes and how they ended, and the largest gap between a reported
peer distance and the distance recomputed from the deterministic action.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch import nn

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

OBS_KEYS = [("learner", "observation"), ("peers", "observation")]


Args = ExampleArgs  # the shared settings: --task, --timesteps, --seed, ...


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """Parse the command line into :class:`Args` (one ``--flag`` per field).

    :param argv: arguments (default ``sys.argv[1:]``)
    """
    return parse_example_args(Args, __doc__, argv)


def make_env(args: Args, peers: Sequence[nn.Module]):
    """The wrapped, float32 TorchRL env and the ipd-zoo env inside it.

    :param args: settings
    :param peers: the frozen peers
    """
    from torchrl.envs import DoubleToFloat, PettingZooWrapper, TransformedEnv

    inner = ipd_zoo.parallel_env(
        args.task,
        peers,
        constraint=ipd_zoo.ConstraintSpec(threshold=args.threshold, start_step=args.start_step),
        max_cycles=args.max_cycles,
        learner_policy="executed",
    )
    wrapped = PettingZooWrapper(
        inner,
        group_map={"learner": ["learner"], "peers": list(inner.possible_agents[1:])},
        categorical_actions=False,
        use_mask=False,  # every agent lives and dies together
        done_on_any=True,
        seed=args.seed,
    )
    return TransformedEnv(wrapped, DoubleToFloat(in_keys=OBS_KEYS)), inner


def make_modules(env, act_dim: int):
    """Learner actor (TanhNormal), its critic, and the policy TorchRL runs for every group."""
    from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
    from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

    obs_dim = env.observation_spec["learner", "observation"].shape[-1]
    spec = env.full_action_spec["learner", "action"]
    net = nn.Sequential(MLP(in_features=obs_dim, out_features=2 * act_dim, num_cells=[64, 64]), NormalParamExtractor())
    actor = ProbabilisticActor(
        TensorDictModule(net, in_keys=[("learner", "observation")], out_keys=[("learner", "loc"), ("learner", "scale")]),
        spec=spec,
        in_keys=[("learner", "loc"), ("learner", "scale")],
        out_keys=[("learner", "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high},
        return_log_prob=True,
    )
    critic = ValueOperator(
        MLP(in_features=obs_dim, out_features=1, num_cells=[64, 64]),
        in_keys=[("learner", "observation")],
        out_keys=[("learner", "state_value")],
    )
    peers_shape = env.full_action_spec["peers", "action"].shape
    idle = TensorDictModule(
        lambda obs: torch.zeros(obs.shape[:-2] + peers_shape),  # held peers: the env ignores it
        in_keys=[("peers", "observation")],
        out_keys=[("peers", "action")],
    )
    return actor, critic, TensorDictSequential(actor, idle)


def deterministic_policy(actor) -> "callable":
    """``fn(obs) -> deterministic action`` of the current actor (the TanhNormal's mode)."""
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    def fn(obs: np.ndarray) -> np.ndarray:
        td = TensorDict({("learner", "observation"): torch.as_tensor(obs, dtype=torch.float32)[None]}, batch_size=[])
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return actor(td)["learner", "action"][0].double().numpy()

    return fn


def _train_and_check(args: Args) -> InteropReport:
    from torchrl.collectors import Collector  # SyncDataCollector before TorchRL 0.15
    from torchrl.envs.utils import check_env_specs
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    torch.manual_seed(args.seed)
    probe = ipd_zoo.parallel_env(args.task)
    obs_dim, act_dim = probe.obs_dim, probe.act_dim
    probe.close()
    peers = [torch_peer(obs_dim, act_dim, seed=1000 * args.seed + j) for j in range(args.num_peers)]
    env, inner = make_env(args, peers)
    check_env_specs(env, seed=args.seed)

    actor, critic, policy = make_modules(env, act_dim)
    recorder = MuRecorder(deterministic_policy(actor))
    inner.set_learner_policy(recorder)  # after check_env_specs, so its steps are not recorded
    env.reset(seed=args.seed)  # start the recorded run from a fresh, seeded episode

    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=1e-3, normalize_advantage=True)
    loss.set_keys(
        action=("learner", "action"),
        sample_log_prob=("learner", "action_log_prob"),
        value=("learner", "state_value"),
        reward=("learner", "reward"),
        done=("learner", "done"),
        terminated=("learner", "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.99, lmbda=0.95)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-4)
    collector = Collector(
        env,
        policy,
        frames_per_batch=args.batch_size,
        total_frames=args.timesteps,
        reset_at_each_iter=False,
        auto_register_policy_transforms=False,  # the policy needs no InitTracker
    )
    # The recorded run starts at the collector's own first reset: drop the probe reset's calls.
    recorder.clear()

    records: list[StepRecord] = []
    returns: list[float] = []
    for batch in collector:
        records += _records(batch)
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params, target_params=loss.target_critic_network_params)
        flat = batch.reshape(-1)
        for _ in range(4):
            for idx in torch.randperm(flat.shape[0]).split(max(args.batch_size // 4, 1)):
                terms = loss(flat[idx])
                total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
                optim.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss.parameters(), 0.5)
                optim.step()
        done = batch["next", "learner", "done"].reshape(-1)
        rewards = batch["next", "learner", "reward"].reshape(-1)
        returns.append(float(rewards.sum() / max(int(done.sum()), 1)))
    collector.shutdown()
    report = summarize("torchrl", recorder, records, peers, max_cycles=args.max_cycles)
    report.extra["reward per finished episode, per batch"] = [round(r, 1) for r in returns]
    return report


def _records(batch) -> list[StepRecord]:
    """One :class:`StepRecord` per collected step, from the groups' ``next`` entries."""
    nxt = batch["next"]
    info = nxt["learner", "info"]
    peers_info = nxt["peers", "info"]
    out = []
    for t in range(batch.shape[0]):
        out.append(
            StepRecord(
                peer_distance=peers_info["distance"][t].double().numpy(),
                peer_action=peers_info["action"][t].double().numpy(),
                terminated=bool(nxt["learner", "terminated"][t].all()),
                truncated=bool(nxt["learner", "truncated"][t].all()),
                constraint_terminated=bool(info["constraint_terminated"][t].item()),
                task_terminated=bool(info["task_terminated"][t].item()),
            )
        )
    return out


def main(args: Args) -> InteropReport:
    """Check the env's specs, train for ``args.timesteps`` env steps, check what TorchRL collected.

    :param args: settings
    :return: the measured :class:`~interop_check.InteropReport`
    """
    with one_torch_thread():
        return _train_and_check(args)


if __name__ == "__main__":
    for line in main(parse_args()).lines():
        print(line)
