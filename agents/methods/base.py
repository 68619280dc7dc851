"""What a population method is: its entry, its settings and context; the step signals it sees and
the hooks it plugs into PPO are the learner's (:mod:`agents.learn.hooks`), named here too.

A method changes PPO through one :class:`MethodHooks` object per member, built by its
:class:`Method` entry from the run's :class:`MethodContext`:

* :meth:`MethodHooks.streams` maps each step's :class:`StepSignals` to the reward streams the
  value heads learn from (one per head);
* :attr:`MethodHooks.gradient_step` turns a minibatch's loss into gradients
  (:mod:`agents.learn.gradient_steps`);
* :meth:`MethodHooks.record_iteration` sees each PPO iteration's episode statistics (the task
  return, ...) and the step count, then :meth:`MethodHooks.end_iteration` runs and returns the
  method's ``metrics.csv`` columns (:attr:`Method.metrics`);
* :meth:`MethodHooks.state_dict` / :meth:`MethodHooks.load_state_dict`: the method's own state,
  saved in checkpoints and restored on resume; :meth:`MethodHooks.metadata` is recorded in
  the member's metadata when it is frozen.

PPO never reads the environment's infos for a method: :meth:`StepSignals.from_step` does,
once per step, and hands the hooks the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from ..learn.gradient_steps import GradientStep, ppo_gradient
from ..learn.hooks import MethodHooks, StepSignals

__all__ = [
    "ROLES",
    "StepSignals",
    "ShapingSettings",
    "MethodContext",
    "MethodHooks",
    "Method",
    "novelty",
    "novelty_input",
    "NOVELTY_SIGNALS",
    "OFFSET_R0",
    "parse_offset",
    "check_offset",
]

#: What a method does with the uniqueness, for the report (which groups and colours by role, not by name):
#: ``baseline`` ignores it; ``constraint`` ends episodes by it; ``shaping`` adds a novelty term to the
#: reward; ``gradient`` learns novelty as a second objective and combines the gradients;
#: ``multiplier`` weighs the constraint's margin by a learned Lagrange multiplier.
ROLES = ("baseline", "constraint", "shaping", "gradient", "multiplier")


#: What a method's novelty term is made of (``--novelty-signal``): ``running``, the learner's running
#: uniqueness ``U_t = min_j mean_{s<=t} d_s,j`` (the official WSR and TNB); ``step``, this step's
#: nearest-peer distance ``min_j d_t,j``, which pays each step for where the learner is at that step.
NOVELTY_SIGNALS = ("running", "step")

#: A novelty offset set to the run's threshold (the paper's ``U - r0``), recorded as this string.
OFFSET_R0 = "r0"


def parse_offset(text: str) -> float | str:
    """A number, or ``r0`` (the run's threshold: the paper's ``U - r0``), from the command line."""
    if text == OFFSET_R0:
        return OFFSET_R0
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"expected a number or 'r0', got {text!r}") from None


def check_offset(value: Any, flag: str) -> None:
    """Raise ``ValueError`` naming ``flag`` unless ``value`` is a finite number or ``"r0"``."""
    if value != OFFSET_R0 and (isinstance(value, bool) or not isinstance(value, (int, float))
                               or not math.isfinite(value)):
        raise ValueError(f"{flag} must be a finite number or 'r0', got {value!r}")


@dataclass(frozen=True)
class ShapingSettings:
    """The numbers a method's reward streams may use."""

    weight: float = 0.5
    """WSR's weight ``w`` of the novelty term"""
    novelty_offset: float = 0.0
    """subtracted from ``U`` in the novelty term (0: the official runs; r0: the paper's form)"""
    novelty_signal: str = "running"
    """what the novelty term is made of: one of :data:`NOVELTY_SIGNALS`"""

    def __post_init__(self) -> None:
        if self.novelty_signal not in NOVELTY_SIGNALS:
            raise ValueError(f"novelty_signal must be one of {', '.join(NOVELTY_SIGNALS)}, got {self.novelty_signal!r}")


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


def novelty_input(step: StepSignals, signal: str) -> np.ndarray:
    """The ``(K,)`` quantity a novelty term is made of: the running uniqueness ``U_t`` (``"running"``)
    or this step's nearest-peer distance ``min_j d_t,j`` (``"step"``; ``nan`` where the env gave none).

    Why both: with one peer, a step's distance ``d_s`` enters every later ``U_t`` with weight
    ``1/(t+1)``, so PPO's discounted return (gamma 0.99) credits it ``sum_{t>=s} 0.99^(t-s)/(t+1)``:
    1.48 at step 20 of a 1000-step episode, 0.60 at step 100, 0.17 at step 500. The running form
    thus pays a learner most for where it is in the first steps and little for a steady gait of
    its own; ``"step"`` credits every step's distance with weight 1 (with several peers ``U_t``'s
    minimum is over the peers' running means, so the weights are those of the nearest peer's).
    The step form's mean over an episode, ``mean_t min_j d_t,j``, is at most the episode's final
    ``U`` (``min_j mean_t d_t,j``): an r0 calibrated on ``U`` is a stricter bar under it.

    :param step: the step's signals.
    :param signal: one of :data:`NOVELTY_SIGNALS`.
    """
    if signal == "running":
        return step.uniqueness
    if signal != "step":
        raise ValueError(f"novelty signal must be one of {', '.join(NOVELTY_SIGNALS)}, got {signal!r}")
    return step.distance if step.distance is not None else np.full(len(step.reward), np.nan)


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
    """how a minibatch's loss becomes the gradients (:mod:`agents.learn.gradient_steps`)"""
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

        :param shaping: the weight and novelty offset (its signal ``"running"``: this view has no
            per-step distance, only the uniqueness it is given).
        :param threshold: r0.
        """
        if shaping.novelty_signal != "running":
            raise ValueError(f"reward_streams takes (reward, uniqueness): it cannot make novelty_signal="
                             f"{shaping.novelty_signal!r}'s term; call make_hooks(...).streams with StepSignals")
        hooks = self.make_hooks(MethodContext(threshold=threshold, shaping=shaping,
                                              settings=self.settings() if self.settings else None))

        def streams(reward: np.ndarray, uniqueness: np.ndarray) -> Sequence[np.ndarray]:
            return hooks.streams(StepSignals.of(reward, uniqueness))

        return streams
