"""PPO's hyper-parameters (light: importing this loads no torch, so the command lines' flags and
their checks answer before it has loaded; :mod:`agents.ppo` re-exports :class:`PPOConfig`)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PPOConfig"]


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
    torch_threads: int = 1
    """threads of torch and of numpy's BLAS (1 is fastest for these small networks: more
    threads only wait on each other, and on a busy machine much longer)"""

    @property
    def batch_size(self) -> int:
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    def validate(self) -> "PPOConfig":
        """Raise ``ValueError`` on an impossible setting; return ``self``."""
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
