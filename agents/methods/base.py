"""What a population method is: the step signals it sees, the hooks it plugs into PPO, its entry.

A method changes PPO through one :class:`MethodHooks` object per member, built by its
:class:`Method` entry from the run's :class:`MethodContext`:

* :meth:`MethodHooks.streams` maps each step's :class:`StepSignals` to the reward streams the
  value heads learn from (one per head);
* :attr:`MethodHooks.gradient_step` turns a minibatch's loss into gradients
  (:mod:`agents.gradient_steps`);
* :meth:`MethodHooks.end_iteration` runs after each PPO iteration and returns the method's
  ``metrics.csv`` columns (:attr:`Method.metrics`);
* :meth:`MethodHooks.state_dict` / :meth:`MethodHooks.load_state_dict`: the method's own state,
  saved in checkpoints and restored on resume; :meth:`MethodHooks.metadata` is recorded in
  the member's metadata when it is frozen.

PPO never reads the environment's infos for a method: :meth:`StepSignals.from_step` does,
once per step, and hands the hooks the result.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..gradient_steps import GradientStep, ppo_gradient

__all__ = [
    "ROLES",
    "StepSignals",
    "ShapingSettings",
    "MethodContext",
    "MethodHooks",
    "Method",
    "novelty",
]

#: What a method does with the uniqueness, for the report (which groups and colours by role, not by name):
#: ``baseline`` ignores it; ``constraint`` ends episodes by it; ``shaping`` adds a novelty term to the
#: reward; ``gradient`` learns novelty as a second objective and combines the gradients;
#: ``multiplier`` weighs the constraint's margin by a learned Lagrange multiplier.
ROLES = ("baseline", "constraint", "shaping", "gradient", "multiplier")


@dataclass(frozen=True)
class StepSignals:
    """What one vector step tells a method, ``(K,)`` arrays (K: the envs)."""

    reward: np.ndarray
    """the task reward"""
    uniqueness: np.ndarray
    """the learner's running uniqueness ``U_t``; not finite where unmeasured (no peers, or an env
    that does not measure it)"""
    constraint_terminated: np.ndarray
    """the constraint ended the episode (an enforced rule)"""
    would_be_terminated: np.ndarray
    """the constraint's rule fired, enforced or only measured"""
    done: np.ndarray
    """the episode ended (terminated or truncated)"""

    @classmethod
    def from_step(cls, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                  infos: Mapping[str, Any]) -> "StepSignals":
        """Read a vector step's infos (the one place that knows the social env's keys).

        :param reward: ``(K,)`` task reward.
        :param terminated: ``(K,)`` from the vector env's step.
        :param truncated: ``(K,)`` from the vector env's step.
        :param infos: the vector infos; an env without the social keys gives ``nan`` uniqueness
            and no constraint events.
        """
        k = len(reward)
        none = np.zeros(k, dtype=bool)
        return cls(
            reward=reward,
            uniqueness=infos.get("uniqueness", np.full(k, np.nan)),
            constraint_terminated=infos.get("constraint_terminated", none),
            would_be_terminated=infos.get("constraint_violated", none),
            done=terminated | truncated,
        )

    @classmethod
    def of(cls, reward: np.ndarray, uniqueness: np.ndarray) -> "StepSignals":
        """Signals with only a reward and a uniqueness (no episode ends): for tests and notebooks.

        :param reward: ``(K,)`` task reward.
        :param uniqueness: ``(K,)`` running uniqueness.
        """
        none = np.zeros(len(reward), dtype=bool)
        return cls(reward, uniqueness, none, none, none)


@dataclass(frozen=True)
class ShapingSettings:
    """The numbers a method's reward streams may use."""

    weight: float = 0.5
    """WSR's weight ``w`` of the novelty term"""
    novelty_offset: float = 0.0
    """subtracted from ``U`` in the novelty term (0: the official runs; r0: the paper's form)"""


@dataclass(frozen=True)
class MethodContext:
    """The run's numbers a method's hooks are built from."""

    threshold: float
    """the run's resolved r0"""
    shaping: ShapingSettings = ShapingSettings()
    """WSR's weight and the novelty offset (resolved: a number)"""
    settings: Any = None
    """an instance of the method's own :attr:`Method.settings` (``None`` if it has none)"""


def novelty(uniqueness: np.ndarray, offset: float) -> np.ndarray:
    """``U - offset`` where ``U`` is finite, else 0 (nothing to be novel against).

    :param uniqueness: ``(K,)`` running uniqueness of the learner (``inf``/``nan`` when unmeasured).
    :param offset: subtracted from ``U``.
    """
    return np.where(np.isfinite(uniqueness), uniqueness - offset, 0.0)


class MethodHooks:
    """What a method changes in one member's PPO; this base is plain PPO (override what differs).

    :param num_values: value heads of the critic, one per reward stream.
    :param gradient_step: how a minibatch's loss becomes the gradients.
    """

    def __init__(self, num_values: int = 1, gradient_step: GradientStep = ppo_gradient):
        self.num_values = num_values
        self.gradient_step = gradient_step

    def streams(self, step: StepSignals) -> Sequence[np.ndarray]:
        """The reward streams of one step, one ``(K,)`` array per value head.

        :param step: the step's signals.
        """
        return [step.reward]

    def end_iteration(self) -> dict[str, float]:
        """Called after each PPO iteration's update; returns the method's metrics columns."""
        return {}

    def state_dict(self) -> dict[str, Any]:
        """The method's own state (saved in checkpoints); plain numbers and lists."""
        return {}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict`'s output.

        :param state: as saved.
        """

    def metadata(self) -> dict[str, Any]:
        """What the member's metadata records of the method when the member is frozen."""
        return self.state_dict()


@dataclass(frozen=True)
class Method:
    """One population method: how it sets up the environment and what it changes in PPO."""

    name: str
    summary: str
    """one line for ``--help``"""
    role: str
    """one of :data:`ROLES`: what the report groups and colours it by"""
    has_peers: bool
    """the member trains against the earlier members (and any seeded peers)"""
    enforce: bool
    """the uniqueness constraint ends episodes (otherwise it is only measured)"""
    hooks: Callable[[MethodContext], MethodHooks]
    """builds one member's :class:`MethodHooks` from the run's numbers"""
    num_values: int = 1
    """value heads of the critic, one per reward stream"""
    gradient_step: GradientStep = ppo_gradient
    """how a minibatch's loss becomes the gradients (:mod:`agents.gradient_steps`)"""
    settings: type | None = None
    """a dataclass of the method's own settings; each field (with ``metadata["help"]``) is a
    ``train_population`` flag, recorded in ``run_config.json`` under ``method_settings``"""
    metrics: tuple[str, ...] = ()
    """the ``metrics.csv`` columns :meth:`MethodHooks.end_iteration` returns (empty for other methods)"""
    paper: bool = False
    """one of the paper's methods: ``ipd-reproduce`` runs these by default"""
    colour: str | None = None
    """a matplotlib colour for figures (``None``: the role's)"""

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"method {self.name!r}: role must be one of {', '.join(ROLES)}, got {self.role!r}")

    def make_hooks(self, context: MethodContext) -> MethodHooks:
        """One member's hooks, checked against the entry (value heads).

        :param context: the run's r0, shaping numbers and the method's settings.
        """
        hooks = self.hooks(context)
        if hooks.num_values != self.num_values:
            raise ValueError(f"method {self.name!r}: hooks have {hooks.num_values} value heads, "
                             f"the entry says {self.num_values}")
        return hooks

    def reward_streams(self, shaping: ShapingSettings, threshold: float = 0.0) -> Callable[[np.ndarray, np.ndarray], Sequence[np.ndarray]]:
        """``(reward, uniqueness) -> streams`` with the run's numbers bound in (a stateless view
        of :meth:`MethodHooks.streams`, for tests and notebooks).

        :param shaping: the weight and novelty offset.
        :param threshold: r0.
        """
        hooks = self.make_hooks(MethodContext(threshold=threshold, shaping=shaping,
                                              settings=self.settings() if self.settings else None))

        def streams(reward: np.ndarray, uniqueness: np.ndarray) -> Sequence[np.ndarray]:
            return hooks.streams(StepSignals.of(reward, uniqueness))

        return streams
