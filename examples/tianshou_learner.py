"""Train the learner with Tianshou 2's PPO on the native AEC env, peers taking their turns.

    .venv/bin/python examples/tianshou_learner.py --timesteps 4000 --seed 0

``ipd_zoo.env(...)`` plays ``peer_0, ..., peer_{M-1}, learner`` each step: the peers' turns come
first and their actions are ignored (the env holds the peers), the learner's turn moves the
task. Tianshou's ``PettingZooEnv`` files each turn as one transition under the agent that
took it, with the reward vector of all agents; ``MultiAgentOnPolicyAlgorithm`` gives each agent
its own slice. Because the learner's turn is the one that moves the task, the learner's reward
is on the learner's transitions (what this example checks); the peers get an idle policy
(zeros) and an algorithm that never updates.

Caveats, from Tianshou's ``PettingZooEnv`` (not patched here):

* a transition's ``info`` is that of the agent that moves *next*: the learner's transition
  carries ``peer_0``'s figures (``distance``, ``action``) for that step, and the learner's own
  info (``constraint_terminated``) is not stored with it. The cause of each termination is
  therefore checked by replaying the learner's actions in the ParallelEnv.
* Tianshou 2.0.1's ``MultiAgentPolicy.forward`` fails on observations without an action mask
  (any continuous task): it reads ``batch.obs_next``, which the collector's action batch does
  not have (``AttributeError: 'dict' object has no attribute 'obs_next'``, marl.py line 157,
  under ``if not hasattr(tmp_batch.obs, "mask")``). :class:`MaskedObservations` (a PettingZoo
  wrapper, Tianshou untouched) adds an all-ones ``action_mask`` so Tianshou takes its masked
  path; the sub-policies then get the ``Batch(obs=..., mask=..., agent_id=...)`` and
  :class:`ObsNet` reads ``.obs`` from it.
* the multi-agent policy applies its own action bounding, not the learner policy's: it is set
  to ``"clip"`` here so sampled Gaussian actions reach the env inside the action space.

The learner's deterministic action (the Gaussian's mean) reaches the env through
``learner_policy``.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any, Sequence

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


Args = ExampleArgs  # the shared settings: --task, --timesteps, --seed, ...


def parse_args(argv: Sequence[str] | None = None) -> Args:
    """Parse the command line into :class:`Args` (one ``--flag`` per field).

    :param argv: arguments (default ``sys.argv[1:]``)
    """
    return parse_example_args(Args, __doc__, argv)


def masked_observations(aec: Any) -> Any:
    """``aec`` with each observation as ``{"observation": obs, "action_mask": ones(A)}``.

    :param aec: the ipd-zoo AEC env
    """
    from gymnasium import spaces
    from pettingzoo.utils.wrappers import BaseWrapper

    class MaskedObservations(BaseWrapper):
        def observe(self, agent: str) -> dict[str, np.ndarray] | None:
            obs = super().observe(agent)
            if obs is None:
                return None
            return {"observation": obs, "action_mask": np.ones(self.action_space(agent).shape, dtype=np.int8)}

        def observation_space(self, agent: str) -> spaces.Space:
            act = self.action_space(agent)
            return spaces.Dict(
                {"observation": super().observation_space(agent), "action_mask": spaces.MultiBinary(act.shape)}
            )

    return MaskedObservations(aec)


def _obs_net(obs_dim: int):
    """Tianshou's ``Net`` that also takes the masked observation ``Batch`` (it reads ``.obs``)."""
    from tianshou.utils.net.common import Net

    class ObsNet(Net):
        def forward(self, obs: Any, state: Any = None, info: Any = None):
            return super().forward(getattr(obs, "obs", obs), state, info)

    return ObsNet(state_shape=obs_dim, hidden_sizes=[64, 64], activation=nn.Tanh)


class _ObsCritic(nn.Module):
    """``V(s)`` that also takes the masked observation ``Batch`` (Tianshou's critics convert
    their input to a tensor first, which a ``Batch`` with string agent ids cannot be)."""

    def __init__(self, obs_dim: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(obs_dim, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, 1))

    def forward(self, obs: Any, **_: Any) -> torch.Tensor:
        return self.net(torch.as_tensor(np.asarray(getattr(obs, "obs", obs)), dtype=torch.float32))


def _idle_algorithm(action_space: Any):
    """A Tianshou on-policy algorithm that acts with zeros and never learns (for held peers)."""
    from tianshou.algorithm.algorithm_base import OnPolicyAlgorithm, Policy, TrainingStats
    from tianshou.data import Batch

    class IdlePolicy(Policy):
        def forward(self, batch: Any, state: Any = None, **kwargs: Any) -> Batch:
            return Batch(act=np.zeros((len(batch.obs), *action_space.shape), dtype=action_space.dtype))

    class IdleAlgorithm(OnPolicyAlgorithm):
        def _update_with_batch(self, batch: Any, batch_size: int | None, repeat: int) -> TrainingStats:
            return TrainingStats()

    return IdleAlgorithm(policy=IdlePolicy(action_space=action_space))


def _learner_algorithm(obs_dim: int, action_space: Any):
    """Tianshou PPO with a tanh-bounded Gaussian mean; returns (algorithm, actor).

    ``deterministic_eval=False``: the multi-agent policy does not pass Tianshou's
    "within a training step" flag on to its members, so a member with deterministic
    evaluation would collect its training data without exploring.
    """
    from tianshou.algorithm import PPO
    from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.utils.net.continuous import ContinuousActorProbabilistic

    actor = ContinuousActorProbabilistic(preprocess_net=_obs_net(obs_dim), action_shape=action_space.shape)
    critic = _ObsCritic(obs_dim)

    def dist_fn(loc_scale: tuple[torch.Tensor, torch.Tensor]) -> torch.distributions.Distribution:
        loc, scale = loc_scale  # the continuous actor's output, as one tuple
        return torch.distributions.Independent(torch.distributions.Normal(loc, scale), 1)

    policy = ProbabilisticActorPolicy(
        actor=actor, dist_fn=dist_fn, action_space=action_space, deterministic_eval=False, action_scaling=False
    )
    algo = PPO(policy=policy, critic=critic, optim=AdamOptimizerFactory(lr=3e-4), ent_coef=0.0, max_grad_norm=0.5)
    return algo, actor


def _train_and_check(args: Args) -> InteropReport:
    from tianshou.algorithm.multiagent.marl import MultiAgentOnPolicyAlgorithm
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv, PettingZooEnv
    from tianshou.utils.torch_utils import policy_within_training_step

    # Tianshou summarises the (N, A) action array of every collect and logs that it is not 1-D.
    logging.getLogger("tianshou.data.stats").setLevel(logging.ERROR)
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    probe = ipd_zoo.parallel_env(args.task)
    obs_dim, space = probe.obs_dim, probe.action_space("learner")
    probe.close()
    peers = [torch_peer(obs_dim, space.shape[0], seed=1000 * args.seed + j) for j in range(args.num_peers)]
    env_kwargs = dict(
        constraint=ipd_zoo.ConstraintSpec(threshold=args.threshold, start_step=args.start_step),
        max_cycles=args.max_cycles,
    )

    learner, actor = _learner_algorithm(obs_dim, space)

    def deterministic(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            (loc, _), _ = actor(torch.as_tensor(obs, dtype=torch.float32)[None])
        return np.clip(loc[0].double().numpy(), space.low, space.high)

    recorder = MuRecorder(deterministic)
    aec = ipd_zoo.env(args.task, peers, learner_policy=recorder, **env_kwargs)
    ts_env = PettingZooEnv(masked_observations(aec))
    agents = list(ts_env.agents)  # peer_0, ..., learner: the AEC turn order
    learner_idx = ts_env.agent_idx["learner"]
    algorithms = [learner if a == "learner" else _idle_algorithm(space) for a in agents]
    marl = MultiAgentOnPolicyAlgorithm(algorithms=algorithms, env=ts_env)
    marl.policy.action_bound_method = "clip"  # the manager maps actions for every agent
    venv = DummyVectorEnv([lambda: ts_env])

    turns_per_step = len(agents)
    collector = Collector(marl, venv, VectorReplayBuffer(args.batch_size * turns_per_step + turns_per_step, 1))
    recorder.clear()  # PettingZooEnv's own reset took no step, but start clean all the same
    collector.reset(gym_reset_kwargs={"seed": args.seed})
    kept: list[Any] = []  # every transition, in order, across updates
    while len(recorder.actions) < args.timesteps:
        with torch.no_grad():  # MultiAgentPolicy deep-copies the actions, which fails on graph tensors
            collector.collect(n_step=args.batch_size * turns_per_step)
        kept.append(collector.buffer.sample(0)[0])  # whole buffer, in insertion order
        with policy_within_training_step(marl.policy):  # what Tianshou's Trainer would set
            marl.update(buffer=collector.buffer, batch_size=max(args.batch_size // 4, 1), repeat=4)
        collector.buffer.reset(keep_statistics=True)

    from tianshou.data import Batch

    data = Batch.cat(kept)
    return _check(data, learner_idx, recorder, peers, args, env_kwargs)


def _check(
    data: Any, learner_idx: int, recorder: MuRecorder, peers: Sequence[nn.Module], args: Args, env_kwargs: dict
) -> InteropReport:
    """Turn Tianshou's transitions into records, replaying the learner's turns in the ParallelEnv.

    :param data: every stored transition, in order (all agents' turns)
    :param learner_idx: the learner's column in the reward vectors
    :param recorder: the learner policy the env called, once per learner turn
    :param peers: the frozen peers
    :param args: the run's settings
    :param env_kwargs: the env's constraint settings, for the replay
    """
    is_learner = np.asarray(data.obs.agent_id) == "learner"  # obs is Batch(agent_id, obs, mask)
    rew = np.asarray(data.rew, dtype=np.float64)  # (N, agents): every agent's reward at each turn
    replay = ipd_zoo.parallel_env(args.task, peers, peers_as_agents=False, learner_policy="executed", **env_kwargs)
    replay.reset(seed=args.seed)  # the collector's first reset had this seed, later ones none
    low, high = replay.task.action_space.low, replay.task.action_space.high
    records: list[StepRecord] = []
    reward_gap, flag_mismatches = 0.0, 0
    for k, row in enumerate(np.flatnonzero(is_learner)):
        executed = np.clip(np.asarray(data.act[row], dtype=np.float64), low, high)  # as the manager clipped it
        mu = recorder.actions[k] if k < len(recorder.actions) else None
        _, rewards, terms, truncs, infos = replay.step({"learner": executed}, deterministic_action=mu)
        info = infos["learner"]
        reward_gap = max(reward_gap, abs(rewards["learner"] - rew[row, learner_idx]))
        stored = (bool(data.terminated[row]), bool(data.truncated[row]))
        flag_mismatches += stored != (terms["learner"], truncs["learner"])
        records.append(
            StepRecord(
                # what Tianshou stored with the learner's turn: peer_0's info for this step
                peer_distance=np.array([data.info.distance[row]]),
                peer_action=np.asarray(data.info.action[row])[None, :],
                terminated=stored[0],
                truncated=stored[1],
                constraint_terminated=bool(info["constraint_terminated"]),
                task_terminated=bool(info["task_terminated"]),
            )
        )
        if terms["learner"] or truncs["learner"]:
            replay.reset()
    report = summarize("tianshou", recorder, records, peers[:1], max_cycles=args.max_cycles)
    report.extra["learner reward on learner turns (sum)"] = round(float(rew[is_learner, learner_idx].sum()), 2)
    report.extra["learner reward on peer turns (max |r|)"] = float(np.abs(rew[~is_learner, learner_idx]).max(initial=0.0))
    report.extra["max |stored learner reward - ParallelEnv replay reward|"] = float(reward_gap)
    report.extra["stored end flags unlike the replay's"] = flag_mismatches
    return report


def main(args: Args) -> InteropReport:
    """Train for ``args.timesteps`` learner turns and check what Tianshou stored.

    :param args: settings
    :return: the measured :class:`~interop_check.InteropReport`; ``extra`` has the reward checks
    """
    with one_torch_thread():
        return _train_and_check(args)


if __name__ == "__main__":
    for line in main(parse_args()).lines():
        print(line)
