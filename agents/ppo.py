"""PPO for continuous control, vectorised over K environments, with the IPD hooks built in.

One readable algorithm file in the spirit of CleanRL's ``ppo_continuous_action.py``:

* actor MLP (tanh) with a tanh-squashed mean and a state-independent log-std; critic MLP;
  orthogonal initialisation;
* observation normalisation (running mean/std, frozen into the member so peers see raw
  observations) and reward scaling (running std of the discounted return);
* GAE, clipped surrogate and value loss, entropy bonus, annealed learning rate (and optionally
  clip range), gradient clipping, advantage normalisation;
* time limits bootstrap (``truncated``), terminations do not; a constraint termination is a
  true terminal.

The population methods only change what the environment and the loss see:

* ``ppo`` / ``ipd``: plain PPO; for IPD the environment ends episodes by the constraint and
  the deterministic action is passed for the distance.
* ``wsr``: reward ``r + w * (U_t - r0)``.
* ``tnb``: a second value head for the novelty return ``sum (U_t - r0)``, a second surrogate,
  and the actor's update along the bisector of the two gradients (:func:`bisector`).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Sequence

import numpy as np
import torch
import torch.nn as nn

from ipd_zoo.peers import FrozenMLP
from ipd_zoo.envs.vector import SocialInfluenceVectorEnv

from .normalization import RewardScaler, RunningMeanStd
from .ppo_loss import FusedPPOLoss, gaussian_entropy, normalise_advantages, reference_ppo_loss

__all__ = ["PPOConfig", "ActorCritic", "PPO", "bisector"]


@dataclass
class PPOConfig:
    """Hyper-parameters. Defaults follow CleanRL's MuJoCo settings, spread over 8 envs."""

    num_envs: int = 8
    """parallel environments (sampling is vectorised over them)"""
    num_steps: int = 256
    """steps per environment per iteration (batch = num_envs * num_steps)"""
    actor_hidden: tuple[int, ...] = (64, 64)
    """hidden sizes of the actor (the paper uses (32, 10) Hopper, (32, 64) Walker2d, (32, 256) HalfCheetah)"""
    critic_hidden: tuple[int, ...] = (64, 64)
    """hidden sizes of the critic"""
    learning_rate: float = 3e-4
    anneal_lr: bool = True
    """linearly anneal the learning rate to 0"""
    anneal_clip: bool = False
    """linearly anneal the clip range to 0 (the official IPD code does)"""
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
    target_kl: float | None = None
    norm_obs: bool = True
    obs_clip: float = 10.0
    norm_reward: bool = True
    log_std_init: float = 0.0
    uniqueness_weight: float = 0.0
    """WSR: reward r + w * (U_t - r0); 0 disables"""
    novelty_bisector: bool = False
    """TNB: novelty value head, novelty surrogate, bisector update"""
    torch_threads: int = 1
    """torch intra-op threads (1 is fastest for these small networks)"""

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    def validate(self) -> "PPOConfig":
        for name in ("num_envs", "num_steps", "num_minibatches", "update_epochs"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.batch_size % self.num_minibatches:
            raise ValueError(
                f"batch size {self.batch_size} (num_envs * num_steps) is not divisible by "
                f"num_minibatches={self.num_minibatches}"
            )
        if not self.actor_hidden or any(h < 1 for h in self.actor_hidden):
            raise ValueError(f"actor_hidden must be positive sizes, got {self.actor_hidden}")
        if not self.critic_hidden or any(h < 1 for h in self.critic_hidden):
            raise ValueError(f"critic_hidden must be positive sizes, got {self.critic_hidden}")
        if not 0 < self.gamma <= 1 or not 0 <= self.gae_lambda <= 1:
            raise ValueError("gamma must be in (0, 1] and gae_lambda in [0, 1]")
        if self.learning_rate <= 0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate}")
        return self


def _layer(n_in: int, n_out: int, std: float) -> nn.Linear:
    layer = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, 0.0)
    return layer


def _mlp(n_in: int, hidden: Sequence[int], n_out: int, out_std: float, squash: bool) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [_layer(n_in, h, math.sqrt(2)), nn.Tanh()]
        n_in = h
    layers.append(_layer(n_in, n_out, out_std))
    if squash:
        layers.append(nn.Tanh())
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """Gaussian policy with a tanh-squashed mean, and a critic with one or two value heads."""

    def __init__(self, obs_dim: int, act_dim: int, cfg: PPOConfig, num_values: int = 1):
        super().__init__()
        self.actor = _mlp(obs_dim, cfg.actor_hidden, act_dim, 0.01, squash=True)
        self.critic = _mlp(obs_dim, cfg.critic_hidden, num_values, 1.0, squash=False)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(cfg.log_std_init)))

    def actor_parameters(self) -> list[nn.Parameter]:
        return [*self.actor.parameters(), self.log_std]

    def entropy(self) -> torch.Tensor:
        """Entropy of the policy; the std is state-independent, so it is the same for every state."""
        return gaussian_entropy(self.log_std)


def bisector(task_grad: torch.Tensor, novelty_grad: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """TNB's update direction (paper Eq. 17) from the task and novelty gradients.

    With ``c = cos(g_f, g_g)``:

    * ``c > 0``: ``g_f + |g_f| / |g_g| * g_g``, i.e. ``|g_f|`` times the sum of the unit vectors,
      which points along the bisector of the two;
    * ``c <= 0``: ``g_f - |g_f| / |g_g| * c * g_g``, the task gradient with its component along
      the novelty gradient removed, so the step no longer decreases novelty. (The paper prints
      this branch with a "+"; only the "-" reading satisfies its own feasibility condition,
      Eq. 14, ``g_g . p >= 0``, so that is what is implemented.)

    Works for ascent directions and for loss gradients alike (the rule commutes with negation).
    """
    nf = task_grad.norm()
    ng = novelty_grad.norm()
    if nf < eps or ng < eps:  # nothing to bisect: follow the task
        return task_grad.clone()
    cos = torch.dot(task_grad, novelty_grad) / (nf * ng)
    if cos > 0:
        return task_grad + (nf / ng) * novelty_grad
    return task_grad - (nf / ng) * cos * novelty_grad


@dataclass
class _Episodes:
    """Training episodes finished during one iteration."""

    returns: list = field(default_factory=list)
    lengths: list = field(default_factory=list)
    early: int = 0


class PPO:
    """PPO on a :class:`~ipd_zoo.envs.vector.SocialInfluenceVectorEnv` (with or without peers).

    :param envs: the vector environment; its peers and constraint define the method.
    :param config: hyper-parameters.
    :param total_timesteps: budget, used to anneal the learning rate.
    :param seed: seeds torch, the sampling noise, minibatch order and the environments.
    """

    def __init__(self, envs: SocialInfluenceVectorEnv, config: PPOConfig, total_timesteps: int, seed: int = 0):
        self.cfg = config.validate()
        if envs.num_envs != config.num_envs:
            raise ValueError(f"envs has {envs.num_envs} copies, config.num_envs is {config.num_envs}")
        if total_timesteps < config.batch_size:
            raise ValueError(f"total_timesteps={total_timesteps} is less than one batch ({config.batch_size})")
        torch.set_num_threads(config.torch_threads)
        torch.manual_seed(seed)
        self.envs = envs
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.obs_dim, self.act_dim = envs.obs_dim, envs.act_dim
        self.num_iterations = total_timesteps // config.batch_size
        self.threshold = envs.constraint.threshold
        self.tnb = config.novelty_bisector
        self.num_values = 2 if self.tnb else 1
        self.agent = ActorCritic(self.obs_dim, self.act_dim, config, self.num_values)
        self.optimizer = torch.optim.Adam(self.agent.parameters(), lr=config.learning_rate, eps=1e-5, fused=True)
        self.obs_rms = RunningMeanStd((self.obs_dim,))
        k = config.num_envs
        self.reward_scalers = [RewardScaler(k, config.gamma) for _ in range(self.num_values)]
        low, high = envs.single_action_space.low, envs.single_action_space.high
        self.action_low, self.action_high = low.astype(np.float32), high.astype(np.float32)
        self.iteration = 0
        self.global_step = 0
        self._episode_return = np.zeros(k)
        self._episode_length = np.zeros(k, dtype=np.int64)
        self._next_obs: np.ndarray | None = None

    # ------------------------------------------------------------------ observation handling
    def _normalise(self, obs: np.ndarray) -> np.ndarray:
        if not self.cfg.norm_obs:
            return obs.astype(np.float32)
        z = (obs - self.obs_rms.mean) / self.obs_rms.std()
        return np.clip(z, -self.cfg.obs_clip, self.cfg.obs_clip).astype(np.float32)

    def _observe(self, raw: np.ndarray) -> np.ndarray:
        if self.cfg.norm_obs:
            self.obs_rms.update(raw)
        return self._normalise(raw)

    def reset_envs(self) -> None:
        """(Re)start all episodes; seeded by the run seed and the iteration reached."""
        obs, _ = self.envs.reset(seed=self.seed * 100_003 + self.iteration * 1_009)
        self._next_obs = self._observe(obs)
        self._episode_return[:] = 0.0
        self._episode_length[:] = 0

    # ------------------------------------------------------------------ one iteration
    def train_iteration(self) -> dict[str, float]:
        """Collect one batch and update. Returns the iteration's metrics."""
        if self._next_obs is None:
            self.reset_envs()
        cfg = self.cfg
        t_start = time.perf_counter()
        T, K, A, D, V = cfg.num_steps, cfg.num_envs, self.act_dim, self.obs_dim, self.num_values
        obs_buf = np.zeros((T, K, D), dtype=np.float32)
        act_buf = np.zeros((T, K, A), dtype=np.float32)
        logp_buf = np.zeros((T, K), dtype=np.float32)
        rew_buf = np.zeros((T, K, V), dtype=np.float32)
        done_buf = np.zeros((T, K), dtype=np.float32)
        val_buf = np.zeros((T, K, V), dtype=np.float32)
        episodes = _Episodes()
        uniq_sum, uniq_n = 0.0, 0

        frac = 1.0 - self.iteration / self.num_iterations
        lr = cfg.learning_rate * (frac if cfg.anneal_lr else 1.0)
        clip = cfg.clip_coef * (frac if cfg.anneal_clip else 1.0)
        for group in self.optimizer.param_groups:
            group["lr"] = lr

        agent = self.agent
        std = np.exp(agent.log_std.detach().numpy()).astype(np.float32)
        log_norm = float(agent.log_std.detach().sum()) + 0.5 * A * math.log(2 * math.pi)
        next_obs = self._next_obs
        for step in range(T):
            obs_buf[step] = next_obs
            with torch.no_grad():
                x = torch.from_numpy(next_obs)
                mean = agent.actor(x).numpy()
                val_buf[step] = agent.critic(x).numpy()
            noise = self.rng.standard_normal((K, A), dtype=np.float32)
            action = mean + std * noise
            act_buf[step] = action
            logp_buf[step] = -0.5 * np.square(noise).sum(axis=1) - log_norm
            raw_obs, reward, terminated, truncated, infos = self.envs.step(
                np.clip(action, self.action_low, self.action_high), deterministic_actions=mean
            )
            done = terminated | truncated
            self._track_episodes(reward, done, infos, episodes)
            uniqueness = infos["uniqueness"]
            finite = np.isfinite(uniqueness)
            if finite.any():
                uniq_sum += float(uniqueness[finite].sum())
                uniq_n += int(finite.sum())
            margin = np.where(finite, uniqueness - self.threshold, 0.0)
            streams = [reward + cfg.uniqueness_weight * margin if cfg.uniqueness_weight else reward]
            if self.tnb:
                streams.append(margin)
            for v, (scaler, stream) in enumerate(zip(self.reward_scalers, streams)):
                rew_buf[step, :, v] = scaler(stream, done) if cfg.norm_reward else stream
            # Time limits bootstrap from the value of the final observation; terminations don't.
            cut = truncated & ~terminated
            if cut.any():
                final = np.stack(infos["final_obs"][cut]).astype(np.float64)
                with torch.no_grad():
                    final_v = agent.critic(torch.from_numpy(self._normalise(final))).numpy()
                rew_buf[step, cut] += cfg.gamma * final_v
            done_buf[step] = done
            next_obs = self._observe(raw_obs)
        self._next_obs = next_obs
        self.global_step += T * K
        t_sample = time.perf_counter() - t_start

        with torch.no_grad():
            last_value = agent.critic(torch.from_numpy(next_obs)).numpy()
        advantages = _gae(rew_buf, val_buf, done_buf, last_value, cfg.gamma, cfg.gae_lambda)
        returns = advantages + val_buf
        stats = self._update(obs_buf, act_buf, logp_buf, advantages, returns, val_buf, clip)
        self.iteration += 1
        elapsed = time.perf_counter() - t_start
        n_ep = len(episodes.returns)
        return {
            "iteration": self.iteration,
            "global_step": self.global_step,
            "episode_return_mean": float(np.mean(episodes.returns)) if n_ep else math.nan,
            "episode_length_mean": float(np.mean(episodes.lengths)) if n_ep else math.nan,
            "episodes": n_ep,
            "early_ratio": episodes.early / n_ep if n_ep else math.nan,
            "uniqueness_mean": uniq_sum / uniq_n if uniq_n else math.nan,
            "sps": T * K / elapsed,
            "sample_time_s": t_sample,
            "update_time_s": elapsed - t_sample,
            "learning_rate": lr,
            **stats,
        }

    def _track_episodes(self, reward: np.ndarray, done: np.ndarray, infos: dict, episodes: _Episodes) -> None:
        self._episode_return += reward
        self._episode_length += 1
        if done.any():
            episodes.returns.extend(self._episode_return[done].tolist())
            episodes.lengths.extend(self._episode_length[done].tolist())
            episodes.early += int((infos["constraint_terminated"] & done).sum())
            self._episode_return[done] = 0.0
            self._episode_length[done] = 0

    # ------------------------------------------------------------------ the update
    def _update(self, obs, actions, logp, advantages, returns, values, clip: float) -> dict[str, float]:
        cfg = self.cfg
        n, size = cfg.batch_size, cfg.minibatch_size
        batch = [
            torch.from_numpy(x.reshape(n, -1))
            for x in (obs, actions, logp[..., None], advantages, returns, values)
        ]
        agent = self.agent
        params = list(agent.parameters())
        actor_params = agent.actor_parameters()
        clipfracs, kls = [], []
        pg_loss = v_loss = torch.zeros(())
        for epoch in range(cfg.update_epochs):
            # One gather per epoch; minibatches are then contiguous slices (views).
            order = torch.from_numpy(self.rng.permutation(n))
            b_obs, b_act, b_logp, b_adv, b_ret, b_val = (x[order] for x in batch)
            diagnose = cfg.target_kl is not None or epoch == cfg.update_epochs - 1
            for start in range(0, n, size):
                mb = slice(start, start + size)
                adv = normalise_advantages(b_adv[mb]) if cfg.norm_adv else b_adv[mb]
                inputs = (agent.actor(b_obs[mb]), agent.log_std, agent.critic(b_obs[mb]), b_act[mb], b_logp[mb, 0])
                settings = (clip, cfg.ent_coef, cfg.vf_coef, cfg.clip_vloss)
                self.optimizer.zero_grad(set_to_none=True)
                if self.tnb:  # two streams, two gradients: the plain autograd loss
                    _, pg_losses, v_loss, entropy, log_ratio = reference_ppo_loss(
                        *inputs, adv, b_ret[mb], b_val[mb], *settings
                    )
                    pg_loss = pg_losses[0]
                    g_task = torch.autograd.grad(pg_loss - cfg.ent_coef * entropy, actor_params, retain_graph=True)
                    g_nov = torch.autograd.grad(pg_losses[1], actor_params, retain_graph=True, allow_unused=True)
                    g_nov = [torch.zeros_like(p) if g is None else g for g, p in zip(g_nov, actor_params)]
                    direction = bisector(_flat(g_task), _flat(g_nov))
                    (cfg.vf_coef * v_loss).backward()
                    _assign_flat(actor_params, direction)
                else:
                    total, pg_loss, v_loss, log_ratio = FusedPPOLoss.apply(
                        *inputs, adv, b_ret[mb], b_val[mb], *settings
                    )
                    total.backward()
                _clip_grad_norm(params, cfg.max_grad_norm)
                self.optimizer.step()
                if diagnose:
                    with torch.no_grad():  # kept as tensors: one conversion at the end
                        log_ratio = log_ratio.detach()
                        kls.append((log_ratio.exp() - 1 - log_ratio).mean())
                        clipfracs.append(((log_ratio.exp() - 1.0).abs() > clip).float().mean())
            if cfg.target_kl is not None and float(torch.stack(kls[-cfg.num_minibatches :]).mean()) > cfg.target_kl:
                break
        entropy = agent.entropy().detach()
        y_pred, y_true = values.reshape(n, -1)[:, 0], returns.reshape(n, -1)[:, 0]
        var_y = np.var(y_true)
        return {
            "policy_loss": float(pg_loss.detach()),
            "value_loss": float(v_loss.detach()),
            "entropy": float(entropy),
            "approx_kl": float(torch.stack(kls).mean()),
            "clipfrac": float(torch.stack(clipfracs).mean()),
            "explained_variance": float(1 - np.var(y_true - y_pred) / var_y) if var_y > 0 else math.nan,
        }

    # ------------------------------------------------------------------ acting and freezing
    def deterministic_action(self, raw_obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.agent.actor(torch.from_numpy(self._normalise(np.asarray(raw_obs)))).numpy()

    def freeze(self) -> FrozenMLP:
        """The current deterministic policy, with its normalisation, as a framework-free peer."""
        if self.cfg.norm_obs:
            return FrozenMLP.from_torch(
                self.agent.actor,
                obs_mean=self.obs_rms.mean,
                obs_std=self.obs_rms.std(),
                obs_clip=self.cfg.obs_clip,
            )
        return FrozenMLP.from_torch(self.agent.actor)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        return {
            "config": asdict(self.cfg),
            "agent": self.agent.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "obs_rms": self.obs_rms.state_dict(),
            "reward_scalers": [s.state_dict() for s in self.reward_scalers],
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "iteration": self.iteration,
            "global_step": self.global_step,
            "num_iterations": self.num_iterations,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a checkpoint; episodes restart (environment states are not saved)."""
        self.agent.load_state_dict(state["agent"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.obs_rms.load_state_dict(state["obs_rms"])
        for scaler, s in zip(self.reward_scalers, state["reward_scalers"]):
            scaler.load_state_dict(s)
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        self.iteration = int(state["iteration"])
        self.global_step = int(state["global_step"])
        self._next_obs = None


def _gae(rewards, values, dones, last_value, gamma: float, lam: float) -> np.ndarray:
    """Generalised advantage estimates ``(T, K, V)``; ``dones[t]`` ends the episode after step t."""
    T = rewards.shape[0]
    adv = np.zeros_like(rewards)
    last = np.zeros_like(rewards[0])
    next_value = last_value
    for t in reversed(range(T)):
        keep = (1.0 - dones[t])[:, None]
        delta = rewards[t] + gamma * next_value * keep - values[t]
        last = delta + gamma * lam * keep * last
        adv[t] = last
        next_value = values[t]
    return adv


def _clip_grad_norm(params: Sequence[torch.Tensor], max_norm: float) -> None:
    """``nn.utils.clip_grad_norm_`` in three foreach ops (it costs ~2x more per call here)."""
    grads = [p.grad for p in params if p.grad is not None]
    total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
    torch._foreach_mul_(grads, torch.clamp(max_norm / (total + 1e-6), max=1.0))


def _flat(grads: Sequence[torch.Tensor]) -> torch.Tensor:
    return torch.cat([g.reshape(-1) for g in grads])


def _assign_flat(params: Sequence[torch.Tensor], flat: torch.Tensor) -> None:
    offset = 0
    for p in params:
        n = p.numel()
        p.grad = flat[offset : offset + n].view_as(p).clone()
        offset += n
