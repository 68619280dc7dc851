"""PPO for continuous control, vectorised over K environments, in the spirit of CleanRL's
``ppo_continuous_action.py``:

* actor MLP (tanh) with a tanh-squashed mean and a state-independent log-std; critic MLP;
  orthogonal initialisation;
* observation normalisation (running mean/std, frozen into the member so peers see raw
  observations) and reward scaling (running std of the discounted return);
* GAE, clipped surrogate and value loss, entropy bonus, annealed learning rate (and optionally
  clip range), gradient clipping, advantage normalisation;
* time limits bootstrap (``truncated``), terminations do not; a constraint termination is a
  true terminal.

Sampling and the update compute in numpy (:mod:`agents.learn.mlp`, :mod:`agents.learn.ppo_loss`,
:mod:`agents.learn.adam`) on parameters that a ``torch.nn.Module`` holds: with 64-unit layers and
64-sample minibatches, torch's per-op overhead, not arithmetic, set the pace (the numpy step
is ~4x faster; ``tests/test_numpy_update.py`` checks it against torch autograd and Adam).

One iteration is :meth:`PPO.collect` (a batch of ``num_steps`` steps in each env) then
:meth:`PPO.update`. A population method changes PPO only through its
:class:`~agents.learn.hooks.MethodHooks`: each step PPO hands them a
:class:`~agents.learn.hooks.StepSignals` (reward, uniqueness, constraint events; PPO reads
no method's info keys itself) and learns from the reward streams they return; their
``gradient_step`` turns a minibatch's loss into gradients (:mod:`agents.learn.gradient_steps`);
``record_iteration`` then ``end_iteration`` run after each update (the first sees the iteration's
episode statistics, the second's metrics join the iteration's), and their state
travels in :meth:`PPO.state_dict`.

PPO trains on any Gymnasium vector env with Box actions in ``SAME_STEP`` autoreset mode. On a
:class:`~ipd_zoo.envs.vector.SocialInfluenceVectorEnv` it hands over the deterministic action
(the tanh mean) each step, which the env compares with the peers' actions.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from threadpoolctl import threadpool_limits

from ipd_zoo.core.gaussian import gaussian_rows
from ipd_zoo.peers import FrozenMLP

from . import critic_process as critic_proc
from .adam import FlatAdam
from .actor_critic import ActorCritic, LayerOutputs
from .gradient_steps import GradientStep, LossSettings, bisector, ppo_gradient
from .hooks import MethodHooks, StepSignals
from .normalization import RewardScaler, RunningMeanStd
from .ppo_config import PPOConfig
from .ppo_loss import normalise_advantages, policy_gradients, ppo_loss, surrogate_loss

__all__ = ["PPOConfig", "PPO", "Rollout", "bisector"]


class _FunctionHooks(MethodHooks):
    """Hooks from a bare ``(reward, uniqueness) -> streams`` function (PPO's older keywords)."""

    def __init__(self, reward_streams: Callable[[np.ndarray, np.ndarray], Sequence[np.ndarray]],
                 num_values: int, gradient_step: GradientStep):
        super().__init__(num_values, gradient_step)
        self._reward_streams = reward_streams

    def streams(self, step: StepSignals) -> Sequence[np.ndarray]:
        return self._reward_streams(step.reward, step.uniqueness)


@dataclass
class Rollout:
    """One iteration's batch, ``(T, K, ...)`` arrays, and what its episodes did."""

    obs: np.ndarray
    actions: np.ndarray
    logp: np.ndarray
    rewards: np.ndarray  #: ``(T, K, V)`` scaled streams, time-limit bootstraps added
    dones: np.ndarray
    values: np.ndarray  #: ``(T, K, V)``
    last_value: np.ndarray | None = None  #: ``(K, V)`` value of the observation after the batch
    episode_returns: list = field(default_factory=list)
    episode_lengths: list = field(default_factory=list)
    early_ends: int = 0  #: episodes the constraint ended
    would_be_ends: int = 0  #: episodes in which the constraint's rule fired (enforced or only measured)
    uniqueness_sum: float = 0.0
    uniqueness_count: int = 0

    @classmethod
    def empty(cls, steps: int, envs: int, obs_dim: int, act_dim: int, num_values: int) -> "Rollout":
        return cls(
            obs=np.zeros((steps, envs, obs_dim), dtype=np.float32),
            actions=np.zeros((steps, envs, act_dim), dtype=np.float32),
            logp=np.zeros((steps, envs), dtype=np.float32),
            rewards=np.zeros((steps, envs, num_values), dtype=np.float32),
            dones=np.zeros((steps, envs), dtype=np.float32),
            values=np.zeros((steps, envs, num_values), dtype=np.float32),
        )

    def episode_metrics(self) -> dict[str, float]:
        n = len(self.episode_returns)
        return {
            "episode_return_mean": float(np.mean(self.episode_returns)) if n else math.nan,
            "episode_length_mean": float(np.mean(self.episode_lengths)) if n else math.nan,
            "episodes": n,
            "early_ratio": self.early_ends / n if n else math.nan,
            "would_be_early_ratio": self.would_be_ends / n if n else math.nan,
            "uniqueness_mean": self.uniqueness_sum / self.uniqueness_count if self.uniqueness_count else math.nan,
        }


StepFn = Callable[[np.ndarray, np.ndarray], tuple]


class PPO:
    """PPO on a Gymnasium vector env with Box actions (``SAME_STEP`` autoreset).

    :param envs: the vector environment, e.g. a :class:`~ipd_zoo.envs.vector.SocialInfluenceVectorEnv`.
    :param config: hyper-parameters.
    :param total_timesteps: budget, rounded down to whole iterations; anneals the learning rate.
    :param seed: seeds torch, the sampling noise, minibatch order and the environments.
    :param hooks: the population method's hooks (:meth:`agents.methods.Method.make_hooks`):
        reward streams, value heads, gradient step, iteration end and state. Given, the three
        keywords below are ignored.
    :param reward_streams: ``(task reward (K,), uniqueness (K,)) -> [stream (K,), ...]``, one
        stream per value head; uniqueness is ``nan`` where the env does not measure it (a
        shorthand for hooks without state).
    :param num_values: value heads (reward streams).
    :param gradient_step: turns a minibatch's loss into gradients (:mod:`agents.learn.gradient_steps`).
    :param critic_process: run the critic's half of each minibatch step on a second process
        (:mod:`agents.learn.critic_process`; the same numbers, bit for bit; worth it on a free
        second core). Taken where the platform allows it and the gradient step is the plain one
        (:attr:`parallel_update` says whether it was; :attr:`updates_in_two` counts the updates
        it ran); call :meth:`close` to end the process.
    """

    def __init__(
        self,
        envs: gym.vector.VectorEnv,
        config: PPOConfig,
        total_timesteps: int,
        seed: int = 0,
        *,
        hooks: MethodHooks | None = None,
        reward_streams: Callable[[np.ndarray, np.ndarray], Sequence[np.ndarray]] | None = None,
        num_values: int = 1,
        gradient_step: GradientStep = ppo_gradient,
        critic_process: bool = False,
    ):
        self.cfg = config.validate()
        _check_vector_env(envs, config.num_envs)
        if total_timesteps < config.batch_size:
            raise ValueError(f"total_timesteps={total_timesteps} is less than one batch ({config.batch_size})")
        torch.set_num_threads(config.torch_threads)
        threadpool_limits(config.torch_threads, user_api="blas")
        torch.manual_seed(seed)
        self.envs = envs
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.obs_dim = int(envs.single_observation_space.shape[0])
        self.act_dim = int(envs.single_action_space.shape[0])
        self.num_iterations = total_timesteps // config.batch_size
        if hooks is None:  # the older keywords; no reward_streams: the task reward alone (plain PPO)
            hooks = (MethodHooks(num_values, gradient_step) if reward_streams is None
                     else _FunctionHooks(reward_streams, num_values, gradient_step))
        self.hooks = hooks
        self.num_values = num_values = self.hooks.num_values
        self.gradient_step = self.hooks.gradient_step
        # The critic process shares the flat vectors: they are made in shared memory before it forks.
        self.parallel_update = critic_process and critic_proc.supported() and self.gradient_step is ppo_gradient
        allocate = critic_proc.shared_zeros if self.parallel_update else None
        self.agent = ActorCritic(self.obs_dim, self.act_dim, config, num_values, allocate=allocate)
        self.optimizer = FlatAdam(self.agent.flat.values, lr=config.learning_rate, eps=1e-5, allocate=allocate)
        self._critic = (critic_proc.CriticProcess(self.agent, self.optimizer, config.batch_size, config.max_grad_norm)
                        if self.parallel_update else None)
        self.updates_in_two = 0  #: updates whose critic half ran on the critic process
        self.obs_rms = RunningMeanStd((self.obs_dim,))
        self.reward_scalers = [RewardScaler(config.num_envs, config.gamma) for _ in range(num_values)]
        low, high = envs.single_action_space.low, envs.single_action_space.high
        self.action_low, self.action_high = low.astype(np.float32), high.astype(np.float32)
        self._step_envs = _bind_step(envs, self.agent)
        self.iteration = 0
        self.global_step = 0
        self._episode_return = np.zeros(config.num_envs)
        self._episode_length = np.zeros(config.num_envs, dtype=np.int64)
        self._episode_violated = np.zeros(config.num_envs, dtype=bool)  # the constraint's rule fired this episode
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
        self._episode_violated[:] = False

    # ------------------------------------------------------------------ one iteration
    def train_iteration(self) -> dict[str, float]:
        """Collect one batch and update. Returns the iteration's metrics."""
        t_start = time.perf_counter()
        lr, clip = self._anneal()
        rollout = self.collect()
        t_sample = time.perf_counter() - t_start
        stats = self.update(rollout, clip)
        episodes = rollout.episode_metrics()
        self.hooks.record_iteration(episodes, self.global_step)
        method_metrics = self.hooks.end_iteration()
        self.iteration += 1
        elapsed = time.perf_counter() - t_start
        steps = self.cfg.batch_size
        return {
            "iteration": self.iteration,
            "global_step": self.global_step,
            **episodes,
            "sps": steps / elapsed,
            "sample_time_s": t_sample,
            "update_time_s": elapsed - t_sample,
            "learning_rate": lr,
            **stats,
            **method_metrics,
        }

    def _anneal(self) -> tuple[float, float]:
        """Set this iteration's learning rate; return it and the clip range."""
        cfg = self.cfg
        frac = 1.0 - self.iteration / self.num_iterations
        lr = cfg.learning_rate * (frac if cfg.anneal_lr else 1.0)
        self.optimizer.lr = lr = float(lr)
        return lr, float(cfg.clip_coef * (frac if cfg.anneal_clip else 1.0))

    def collect(self) -> Rollout:
        """Step every env ``num_steps`` times with the current policy; return the batch."""
        if self._next_obs is None:
            self.reset_envs()
        cfg, agent = self.cfg, self.agent
        T, K, A = cfg.num_steps, cfg.num_envs, self.act_dim
        batch = Rollout.empty(T, K, self.obs_dim, A, self.num_values)
        std = np.exp(agent.log_std_np).astype(np.float32)
        log_norm = float(agent.log_std_np.sum()) + 0.5 * A * math.log(2 * math.pi)
        next_obs = self._next_obs
        for step in range(T):
            batch.obs[step] = next_obs
            mean = agent.actor_np(next_obs)
            batch.values[step] = agent.critic_np(next_obs)
            noise = self.rng.standard_normal((K, A), dtype=np.float32)
            action = mean + std * noise
            batch.actions[step] = action
            batch.logp[step] = -0.5 * np.square(noise).sum(axis=1) - log_norm
            raw_obs, reward, terminated, truncated, infos = self._step_envs(
                np.clip(action, self.action_low, self.action_high), mean
            )
            self._record(batch, step, reward, terminated, truncated, infos)
            next_obs = self._observe(raw_obs)
        self._next_obs = next_obs
        self.global_step += T * K
        batch.last_value = agent.critic_np(next_obs)
        return batch

    def _record(self, batch: Rollout, step: int, reward, terminated, truncated, infos: dict) -> None:
        """Store the step's reward streams (scaled, time limits bootstrapped) and its episode stats."""
        signals = StepSignals.from_step(reward, terminated, truncated, infos)
        done = signals.done
        batch.dones[step] = done
        self._track_episodes(batch, signals)
        uniqueness = signals.uniqueness
        finite = np.isfinite(uniqueness)
        if finite.any():
            batch.uniqueness_sum += float(uniqueness[finite].sum())
            batch.uniqueness_count += int(finite.sum())
        streams = self.hooks.streams(signals)
        if len(streams) != self.num_values:
            raise ValueError(f"reward streams: the method's hooks returned {len(streams)} streams for "
                             f"{self.num_values} value heads")
        for v, (scaler, stream) in enumerate(zip(self.reward_scalers, streams)):
            batch.rewards[step, :, v] = scaler(stream, done) if self.cfg.norm_reward else stream
        # Time limits bootstrap from the value of the final observation; terminations don't.
        cut = truncated & ~terminated
        if cut.any():
            final = np.stack(infos["final_obs"][cut]).astype(np.float64)
            batch.rewards[step, cut] += self.cfg.gamma * self.agent.critic_np(self._normalise(final))

    def _track_episodes(self, batch: Rollout, signals: StepSignals) -> None:
        done = signals.done
        self._episode_return += signals.reward
        self._episode_length += 1
        self._episode_violated |= signals.would_be_terminated
        if done.any():
            batch.episode_returns.extend(self._episode_return[done].tolist())
            batch.episode_lengths.extend(self._episode_length[done].tolist())
            batch.early_ends += int((signals.constraint_terminated & done).sum())
            # Would the constraint have ended it? An enforced rule ends the episode where it fires,
            # so for IPD this equals early_ends; for WSR and TNB it is what enforcing would do.
            batch.would_be_ends += int((self._episode_violated & done).sum())
            self._episode_return[done] = 0.0
            self._episode_length[done] = 0
            self._episode_violated[done] = False

    # ------------------------------------------------------------------ the update
    def update(self, batch: Rollout, clip: float) -> dict[str, float]:
        """``update_epochs`` passes of minibatch gradient steps over the batch; returns loss diagnostics.

        :param batch: from :meth:`collect`.
        :param clip: this iteration's clip range.
        """
        if self._critic is not None:
            return self._update_in_two(batch, clip)
        cfg, agent = self.cfg, self.agent
        advantages, returns = self._advantages(batch)
        n, size = cfg.batch_size, cfg.minibatch_size
        flat = [x.reshape(n, -1) for x in (batch.obs, batch.actions, batch.logp, advantages, returns, batch.values)]
        settings = LossSettings(clip, cfg.ent_coef, cfg.vf_coef, cfg.clip_vloss)
        log_ratios: list[np.ndarray] = []
        loss = None
        for epoch in range(cfg.update_epochs):
            # One gather per epoch; minibatches are then contiguous slices (views).
            order = self.rng.permutation(n)
            b_obs, b_act, b_logp, b_adv, b_ret, b_val = (x[order] for x in flat)
            diagnose = cfg.target_kl is not None or epoch == cfg.update_epochs - 1
            for start in range(0, n, size):
                mb = slice(start, start + size)
                adv = normalise_advantages(b_adv[mb]) if cfg.norm_adv else b_adv[mb]
                forward = agent.forward_pass(b_obs[mb])
                loss = ppo_loss(forward.mean, agent.log_std_np, forward.value, b_act[mb], b_logp[mb, 0],
                                adv, b_ret[mb], b_val[mb], clip, cfg.clip_vloss)
                self.gradient_step(agent, forward, loss, settings)
                _clip_grad_norm(agent.grads, cfg.max_grad_norm)
                self.optimizer.step(agent.grads)
                if diagnose:
                    log_ratios.append(loss.log_ratio)
            if cfg.target_kl is not None and _approx_kl(log_ratios[-cfg.num_minibatches :]) > cfg.target_kl:
                break
        return _update_metrics(loss.policy, loss.value, agent.entropy(), log_ratios, clip, batch.values, returns)

    def _update_in_two(self, batch: Rollout, clip: float) -> dict[str, float]:
        """:meth:`update` with the critic's half of each minibatch step on the critic process: the
        same operations on the same numbers (``ppo_loss`` split into its two halves, one gradient
        clip over the whole vector, Adam in two parts)."""
        cfg, agent, critic = self.cfg, self.agent, self._critic
        clip = float(clip)  # a numpy scalar would compute in float64 here and in float32 there
        advantages, returns = self._advantages(batch)
        n, size = cfg.batch_size, cfg.minibatch_size
        obs, act, logp, adv_all, ret, val = (x.reshape(n, -1) for x in (batch.obs, batch.actions, batch.logp,
                                                                        advantages, returns, batch.values))
        log_ratios: list[np.ndarray] = []
        policy = None
        try:
            critic.begin(clip, cfg.vf_coef, cfg.clip_vloss, size)
            for epoch in range(cfg.update_epochs):
                order = self.rng.permutation(n)
                critic.gather(obs, ret, val, order)
                b_obs, b_act, b_logp, b_adv = critic.obs, act[order], logp[order], adv_all[order]
                diagnose = cfg.target_kl is not None or epoch == cfg.update_epochs - 1
                weights = [1.0] + [0.0] * (b_adv.shape[1] - 1)
                for start in range(0, n, size):
                    mb = slice(start, start + size)
                    critic.start(start)
                    adv = normalise_advantages(b_adv[mb]) if cfg.norm_adv else b_adv[mb]
                    acts = agent.actor_np.forward(b_obs[mb])
                    policy = surrogate_loss(acts[-1], agent.log_std_np, b_act[mb], b_logp[mb, 0], adv, clip)
                    g_mean, g_log_std = policy_gradients(policy, weights, cfg.ent_coef)
                    agent.backward_pass_actor(acts, g_mean, g_log_std)
                    scale = critic.gradient_scale()
                    if scale < 1.0:
                        for part in critic.actor_parts:
                            agent.grads[part] *= scale
                    self.optimizer.step(agent.grads, critic.actor_parts)
                    if diagnose:
                        log_ratios.append(policy.log_ratio)
                if cfg.target_kl is not None and _approx_kl(log_ratios[-cfg.num_minibatches :]) > cfg.target_kl:
                    break
            value_losses = critic.finish()
        except BaseException:
            # Interrupted (or the critic process failed) part-way: it could wait for a step that
            # never comes. End it; later updates run serially, with the same numbers.
            critic.abandon()
            self._critic = None
            raise
        self.updates_in_two += 1
        return _update_metrics(policy.policy, value_losses, agent.entropy(), log_ratios, clip, batch.values, returns)

    def _advantages(self, batch: Rollout) -> tuple[np.ndarray, np.ndarray]:
        """The batch's GAE advantages and returns (advantages + values), ``(T, K, V)`` each."""
        cfg = self.cfg
        advantages = _gae(batch.rewards, batch.values, batch.dones, batch.last_value, cfg.gamma, cfg.gae_lambda)
        return advantages, advantages + batch.values

    def close(self) -> None:
        """End the critic process, if there is one; later updates (if any) run serially, with the
        same numbers."""
        if self._critic is not None:
            self._critic.close()
            self._critic = None

    # ------------------------------------------------------------------ freezing
    def freeze(self) -> FrozenMLP:
        """The current deterministic policy, with its normalisation, as a framework-free peer."""
        action_std = self._action_std()  # the Gaussian's std, kept for metric "w2"
        if self.cfg.norm_obs:
            return FrozenMLP.from_torch(
                self.agent.actor,
                obs_mean=self.obs_rms.mean,
                obs_std=self.obs_rms.std(),
                obs_clip=self.cfg.obs_clip,
                action_std=action_std,
            )
        return FrozenMLP.from_torch(self.agent.actor, action_std=action_std)

    def _action_std(self) -> np.ndarray:
        """The policy's state-independent std, ``exp(log_std)`` in float64."""
        return np.exp(self.agent.log_std_np.astype(np.float64))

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
            "method": self.hooks.state_dict(),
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
        if state.get("method"):  # checkpoints from before method state have none: the hooks' start
            self.hooks.load_state_dict(state["method"])
        self._next_obs = None


def _check_vector_env(envs: Any, num_envs: int) -> None:
    """Refuse envs PPO cannot train on, naming what is wrong."""
    space = envs.single_action_space
    if not isinstance(space, gym.spaces.Box):
        raise ValueError(f"PPO needs Box (continuous) actions, got {space}")
    metadata = getattr(envs, "metadata", None) or {}
    mode = metadata.get("autoreset_mode")
    if mode != AutoresetMode.SAME_STEP:
        raise ValueError(
            f"PPO needs a vector env made with autoreset_mode=AutoresetMode.SAME_STEP (got {mode}), "
            "so that infos['final_obs'] holds the last observation of each episode"
        )
    if envs.num_envs != num_envs:
        raise ValueError(f"envs has {envs.num_envs} copies, config.num_envs is {num_envs}")


def _bind_step(envs: Any, agent: ActorCritic) -> StepFn:
    """``step(actions, deterministic_actions)`` for this env; only envs that compare actions take the second.

    A social env (:class:`~ipd_zoo.envs.vector.SocialInfluenceVectorEnv`) takes them through
    ``set_deterministic_actions``, which Gymnasium's vector wrappers pass on via ``.unwrapped``.
    One whose metric compares Gaussian policies (``w2``) takes ``[mean, std]`` rows: the std is
    the agent's own, read at every step (the update changes it).
    """
    unwrapped = getattr(envs, "unwrapped", envs)
    set_deterministic = getattr(unwrapped, "set_deterministic_actions", None)
    if set_deterministic is None:
        return lambda actions, mean: envs.step(actions)
    if getattr(unwrapped, "compares_gaussian", False):

        def step_gaussian(actions: np.ndarray, mean: np.ndarray) -> tuple:
            set_deterministic(gaussian_rows(mean, np.exp(agent.log_std_np.astype(np.float64))))
            return envs.step(actions)

        return step_gaussian

    def step(actions: np.ndarray, mean: np.ndarray) -> tuple:
        set_deterministic(mean)
        return envs.step(actions)

    return step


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


def _approx_kl(log_ratios: Sequence[np.ndarray]) -> float:
    """The ``(r - 1) - log r`` estimate of KL(old || new), over these minibatches."""
    log_ratio = np.concatenate(log_ratios)
    return float((np.expm1(log_ratio) - log_ratio).mean())


def _update_metrics(policy_loss: np.ndarray, value_loss: np.ndarray, entropy: float, log_ratios: list, clip: float,
                    values: np.ndarray, returns: np.ndarray) -> dict:
    n = values.shape[0] * values.shape[1]
    y_pred, y_true = values.reshape(n, -1)[:, 0], returns.reshape(n, -1)[:, 0]
    var_y = np.var(y_true)
    log_ratio = np.concatenate(log_ratios)
    return {
        "policy_loss": float(policy_loss[0]),
        "value_loss": float(value_loss.sum()),
        "entropy": entropy,
        "approx_kl": _approx_kl(log_ratios),
        "clipfrac": float((np.abs(np.expm1(log_ratio)) > clip).mean()),
        "explained_variance": float(1 - np.var(y_true - y_pred) / var_y) if var_y > 0 else math.nan,
    }


def _clip_grad_norm(grads: np.ndarray, max_norm: float) -> None:
    """Scale the flat gradient in place so that its norm is at most ``max_norm`` (as torch's
    ``clip_grad_norm_``: by ``max_norm / (norm + 1e-6)`` where that is below 1)."""
    norm = math.sqrt(float(np.dot(grads, grads)))
    scale = max_norm / (norm + 1e-6)
    if scale < 1.0:
        grads *= scale
