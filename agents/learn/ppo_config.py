"""PPO's hyper-parameters (light: importing this loads no torch, so the command lines' flags and
their checks answer before it has loaded; :mod:`agents.learn.ppo` re-exports :class:`PPOConfig`).

Every field carries its help in ``metadata["help"]``: ``train_population`` builds one flag per
field from it (:func:`agents.apps.arguments.add_field_flags`), and :func:`check_ppo_settings` checks a
mapping of settings (``--ppo JSON``, a grid's presets) against the fields' types.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

__all__ = ["PPOConfig", "check_ppo_settings"]


def _hp(default: Any, help: str) -> Any:
    """A hyper-parameter with its help."""
    return field(default=default, metadata={"help": help})


@dataclass
class PPOConfig:
    """Hyper-parameters. Defaults follow CleanRL's MuJoCo settings, spread over 8 envs, with 128-128
    networks where CleanRL has 64-64: on ten Hopper seeds at 1M steps the wider networks lost no seed
    where 64-64 lost four (benchmarks/RESULTS.md, 6v)."""

    num_envs: int = _hp(8, "parallel environments (sampling is vectorised over them)")
    num_steps: int = _hp(256, "steps per environment per iteration (batch = num_envs * num_steps)")
    actor_hidden: tuple[int, ...] = _hp(
        (128, 128), "hidden sizes of the actor (the paper uses (32, 10) Hopper, (32, 64) Walker2d, (32, 256) HalfCheetah)")
    critic_hidden: tuple[int, ...] = _hp((128, 128), "hidden sizes of the critic, e.g. 128,128 (the official IPD "
                                                     "code and CleanRL use 64,64)")
    learning_rate: float = _hp(3e-4, "Adam's learning rate (annealed with --anneal-lr)")
    anneal_lr: bool = _hp(True, "linearly anneal the learning rate to 0")
    anneal_clip: bool = _hp(False, "linearly anneal the clip range to 0 (the official IPD code does)")
    gamma: float = _hp(0.99, "discount factor, in (0, 1]")
    gae_lambda: float = _hp(0.95, "GAE's lambda, in [0, 1]")
    num_minibatches: int = _hp(32, "minibatches per epoch (the batch must divide evenly)")
    update_epochs: int = _hp(10, "passes over each batch per iteration")
    norm_adv: bool = _hp(True, "normalise the advantages per minibatch")
    clip_coef: float = _hp(0.2, "PPO's clip range of the probability ratio")
    clip_vloss: bool = _hp(True, "clip the value loss as the surrogate is")
    ent_coef: float = _hp(0.0, "weight of the entropy bonus")
    vf_coef: float = _hp(0.5, "weight of the value loss")
    max_grad_norm: float = _hp(0.5, "gradients are scaled down to this norm")
    target_kl: float | None = _hp(None, "stop an iteration's epochs once the approximate KL exceeds this ('none': never)")
    norm_obs: bool = _hp(True, "normalise observations by their running mean and std (frozen into the member)")
    obs_clip: float = _hp(10.0, "normalised observations are clipped to +- this")
    norm_reward: bool = _hp(True, "scale rewards by the running std of the discounted return")
    log_std_init: float = _hp(0.0, "initial log standard deviation of the Gaussian policy")
    torch_threads: int = _hp(1, "threads of torch and of numpy's BLAS (1 is fastest for these small networks: "
                                "more threads only wait on each other, and on a busy machine much longer)")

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


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


#: Whether a value fits a field's (string) annotation, and the type's name for the error.
_CHECKS = {
    "int": (lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer"),
    "float": (_is_number, "a finite number"),
    "bool": (lambda v: isinstance(v, bool), "true or false"),
    "tuple[int, ...]": (lambda v: isinstance(v, (list, tuple)) and all(isinstance(x, int) and not isinstance(x, bool)
                                                                       for x in v), "a list of integers"),
    "float | None": (lambda v: v is None or _is_number(v), "a finite number or null"),
}


def check_ppo_settings(settings: Mapping[str, Any], owned: Mapping[str, str] | None = None,
                       where: str = "--ppo") -> None:
    """Raise ``ValueError`` for a key that another flag owns (naming the flag), a key that is not
    a :class:`PPOConfig` field (the message lists the valid ones) or a value of the wrong type
    (naming the key and the type expected).

    :param settings: field name -> value, e.g. parsed from ``--ppo JSON``.
    :param owned: field name -> the flag that sets it instead.
    :param where: how the message names the settings' source.
    """
    owned = owned or {}
    for key in settings:
        if key in owned:
            raise ValueError(f"{where} sets {key}, which is the run's {owned[key]}: use {owned[key]} instead")
    known = {f.name: f for f in fields(PPOConfig) if f.name not in owned}
    unknown = sorted(set(settings) - set(known))
    if unknown:
        raise ValueError(f"{where}: unknown PPO settings {', '.join(unknown)}; "
                         f"valid keys: {', '.join(known)}")
    for key, value in settings.items():
        fits, expected = _CHECKS[str(known[key].type)]
        if not fits(value):
            raise ValueError(f"{where}: {key} must be {expected}, got {value!r}")
