"""A compact PPO with the algorithm and settings of CleanRL's ``ppo_continuous_action.py``.

Written for ipd-zoo's benchmarks (``scripts/bench_time_to_return.py``) from the published
settings of that script, as the third learner beside ours and Stable-Baselines3's:

* one environment, 2048 steps per iteration, 32 minibatches (of 64), 10 epochs;
* Adam (eps 1e-5), learning rate 3e-4 annealed linearly to 0 over ``total_timesteps``;
* GAE with gamma 0.99 and lambda 0.95; a truncated episode is treated as ended (no bootstrap
  from its last state), as in CleanRL;
* per-minibatch advantage normalisation, clipped surrogate (0.2) and clipped value loss,
  entropy coefficient 0, value coefficient 0.5, gradient norm clipped at 0.5;
* separate 64-64 tanh actor and critic, orthogonal initialisation (sqrt 2 hidden, 0.01 actor
  output, 1 critic output), a state-independent log-std starting at 0; the Gaussian's mean is
  not squashed, the env clips the action;
* Gymnasium wrappers, innermost first: RecordEpisodeStatistics (so the recorded returns are the
  raw task reward), ClipAction, NormalizeObservation, observation clip to [-10, 10],
  NormalizeReward (gamma 0.99), reward clip to [-10, 10].

Torch runs with its default thread count (CleanRL does not set it).

    .venv/bin/python benchmarks/cleanrl_ppo.py --task Hopper-v5 --total-timesteps 100000 --seed 0
"""

from __future__ import annotations

import argparse
import math
import random
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn

__all__ = ["CleanRLSettings", "make_env", "train"]


@dataclass(frozen=True)
class CleanRLSettings:
    """CleanRL ``ppo_continuous_action.py``'s defaults (``total_timesteps`` is :func:`train`'s argument)."""

    num_steps: int = 2048
    learning_rate: float = 3e-4
    anneal_lr: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.95
    num_minibatches: int = 32
    update_epochs: int = 10
    norm_adv: bool = True
    clip_coef: float = 0.2
    clip_vloss: bool = True
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    hidden: int = 64


#: ``on_iteration(global_step, finished episode returns) -> stop?``, called after each update.
IterationHook = Callable[[int, Sequence[float]], bool]


def make_env(task: str, gamma: float) -> gym.Env:
    """The task with CleanRL's wrapper stack (see the module docstring)."""
    env = gym.make(task)
    env = gym.wrappers.RecordEpisodeStatistics(env)
    env = gym.wrappers.ClipAction(env)
    env = gym.wrappers.NormalizeObservation(env)
    env = gym.wrappers.TransformObservation(env, lambda obs: np.clip(obs, -10.0, 10.0), env.observation_space)
    env = gym.wrappers.NormalizeReward(env, gamma=gamma)
    env = gym.wrappers.TransformReward(env, lambda r: float(np.clip(r, -10.0, 10.0)))
    return env


def _linear(n_in: int, n_out: int, std: float) -> nn.Linear:
    layer = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(layer.weight, std)
    nn.init.zeros_(layer.bias)
    return layer


class _Agent(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int):
        super().__init__()
        root2 = math.sqrt(2.0)
        self.critic = nn.Sequential(
            _linear(obs_dim, hidden, root2), nn.Tanh(), _linear(hidden, hidden, root2), nn.Tanh(), _linear(hidden, 1, 1.0)
        )
        self.actor_mean = nn.Sequential(
            _linear(obs_dim, hidden, root2), nn.Tanh(), _linear(hidden, hidden, root2), nn.Tanh(), _linear(hidden, act_dim, 0.01)
        )
        self.actor_logstd = nn.Parameter(torch.zeros(act_dim))

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        mean = self.actor_mean(obs)
        return torch.distributions.Normal(mean, self.actor_logstd.expand_as(mean).exp())


def train(
    task: str,
    total_timesteps: int,
    seed: int = 0,
    on_iteration: IterationHook | None = None,
    settings: CleanRLSettings = CleanRLSettings(),
    on_start: Callable[[], None] | None = None,
) -> int:
    """Train on ``task`` for ``total_timesteps // num_steps`` iterations (or until the hook says stop).

    :param task: a Gymnasium id with Box actions.
    :param total_timesteps: the budget; also the learning-rate anneal horizon, as CleanRL's.
    :param seed: seeds Python, numpy, torch, the env and its action space.
    :param on_iteration: called after each iteration's update with the steps so far and the raw
        returns of the episodes that ended in that iteration; returning ``True`` stops training.
    :param settings: the hyper-parameters (CleanRL's by default).
    :param on_start: called once the env and the networks are built, just before the first reset
        (where a benchmark starts its training-loop clock).
    :returns: the env steps taken.
    """
    s = settings
    batch = s.num_steps
    if total_timesteps < batch:
        raise ValueError(f"total_timesteps={total_timesteps} is less than one batch ({batch})")
    minibatch = batch // s.num_minibatches
    num_iterations = total_timesteps // batch
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)

    env = make_env(task, s.gamma)
    env.action_space.seed(seed)
    obs_dim = int(np.prod(env.observation_space.shape))
    act_dim = int(np.prod(env.action_space.shape))
    agent = _Agent(obs_dim, act_dim, s.hidden)
    optimizer = torch.optim.Adam(agent.parameters(), lr=s.learning_rate, eps=1e-5)

    obs_buf = torch.zeros((batch, obs_dim))
    act_buf = torch.zeros((batch, act_dim))
    logp_buf = torch.zeros(batch)
    rew_buf = torch.zeros(batch)
    done_buf = torch.zeros(batch)  # whether the episode had ended before this step's observation
    val_buf = torch.zeros(batch)

    if on_start is not None:
        on_start()
    obs_np, _ = env.reset(seed=seed)
    next_obs = torch.as_tensor(obs_np, dtype=torch.float32)
    next_done = 0.0
    global_step = 0
    try:
        for iteration in range(num_iterations):
            if s.anneal_lr:
                for group in optimizer.param_groups:
                    group["lr"] = s.learning_rate * (1.0 - iteration / num_iterations)
            returns_ended: list[float] = []
            for t in range(batch):
                obs_buf[t] = next_obs
                done_buf[t] = next_done
                with torch.no_grad():
                    dist = agent.distribution(next_obs)
                    action = dist.sample()
                    logp_buf[t] = dist.log_prob(action).sum()
                    val_buf[t] = agent.critic(next_obs)[0]
                act_buf[t] = action
                obs_np, reward, terminated, truncated, info = env.step(action.numpy())
                rew_buf[t] = float(reward)
                next_done = float(terminated or truncated)
                if terminated or truncated:
                    returns_ended.append(float(info["episode"]["r"]))
                    obs_np, _ = env.reset()
                next_obs = torch.as_tensor(obs_np, dtype=torch.float32)
            global_step += batch

            advantages = _gae(agent, next_obs, next_done, rew_buf, val_buf, done_buf, s.gamma, s.gae_lambda)
            targets = advantages + val_buf
            for _ in range(s.update_epochs):
                order = torch.randperm(batch)
                for start in range(0, batch, minibatch):
                    idx = order[start : start + minibatch]
                    _minibatch_step(agent, optimizer, s, obs_buf[idx], act_buf[idx], logp_buf[idx],
                                    advantages[idx], targets[idx], val_buf[idx])
            if on_iteration is not None and on_iteration(global_step, returns_ended):
                break
    finally:
        env.close()
    return global_step


def _gae(agent: _Agent, next_obs: torch.Tensor, next_done: float, rewards: torch.Tensor, values: torch.Tensor,
         dones: torch.Tensor, gamma: float, lam: float) -> torch.Tensor:
    """Generalised advantage estimates; an ended episode (terminated or truncated) does not bootstrap."""
    with torch.no_grad():
        next_value = agent.critic(next_obs)[0]
    advantages = torch.zeros_like(rewards)
    running = 0.0
    n = len(rewards)
    for t in reversed(range(n)):
        if t == n - 1:
            live, following = 1.0 - next_done, next_value
        else:
            live, following = 1.0 - dones[t + 1], values[t + 1]
        delta = rewards[t] + gamma * following * live - values[t]
        running = delta + gamma * lam * live * running
        advantages[t] = running
    return advantages


def _minibatch_step(agent: _Agent, optimizer: torch.optim.Optimizer, s: CleanRLSettings, obs: torch.Tensor,
                    actions: torch.Tensor, old_logp: torch.Tensor, adv: torch.Tensor, targets: torch.Tensor,
                    old_values: torch.Tensor) -> None:
    dist = agent.distribution(obs)
    logp = dist.log_prob(actions).sum(1)
    entropy = dist.entropy().sum(1)
    ratio = (logp - old_logp).exp()
    if s.norm_adv:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    pg_loss = torch.max(-adv * ratio, -adv * ratio.clamp(1 - s.clip_coef, 1 + s.clip_coef)).mean()
    values = agent.critic(obs).squeeze(1)
    if s.clip_vloss:
        clipped = old_values + (values - old_values).clamp(-s.clip_coef, s.clip_coef)
        v_loss = 0.5 * torch.max((values - targets) ** 2, (clipped - targets) ** 2).mean()
    else:
        v_loss = 0.5 * ((values - targets) ** 2).mean()
    loss = pg_loss - s.ent_coef * entropy.mean() + s.vf_coef * v_loss
    optimizer.zero_grad()
    loss.backward()
    nn.utils.clip_grad_norm_(agent.parameters(), s.max_grad_norm)
    optimizer.step()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="Hopper-v5", help="Gymnasium task with Box actions (default: Hopper-v5)")
    parser.add_argument("--total-timesteps", type=int, default=1_000_000, help="budget and anneal horizon (default: 1000000)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default: 0)")
    args = parser.parse_args()
    start = time.perf_counter()

    def show(step: int, returns: Sequence[float]) -> bool:
        mean = f"{np.mean(returns):.1f}" if returns else "-"
        print(f"step {step}: {time.perf_counter() - start:.1f} s, return {mean} ({len(returns)} episodes)", flush=True)
        return False

    train(args.task, args.total_timesteps, args.seed, show)


if __name__ == "__main__":
    main()
