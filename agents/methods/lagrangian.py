"""Lagrangian IPD: the uniqueness constraint ``U >= r0`` as a Lagrange multiplier, not as episode ends.

Constrained RL's dual ascent (Reward Constrained Policy Optimization, Tessler, Mankowitz and
Mannor 2019; the PPO-Lagrangian baseline of Safety Gym, Ray, Achiam and Amodei 2019) applied to
IPD's constraint. PPO learns from one reward stream,

    ``r + lambda (U - offset)``  (the term is 0 where ``U`` is not finite: nothing to be novel against),

and after each iteration the multiplier follows the measured violation,

    ``v = mean over the iteration's steps of (r0 - U_t)``  (steps where ``U_t`` is finite),
    ``lambda <- max(0, lambda + lr * v)``.

``v`` is the signed margin, not its negative part: while the member clears r0 on average,
lambda shrinks back towards 0 and the task reward takes over again (the dual of the average
constraint; the negative part would only ever raise it). An iteration without a finite ``U``
leaves lambda as it is.

**The reward's offset** (``--lagrange-offset``, default 0). The Lagrangian of the average
constraint has the margin ``U - r0`` in the reward (``--lagrange-offset r0``). On a task whose
episodes end when the agent falls, that form pays a learner to fall: every step below r0
costs ``lambda (r0 - U)``, so once lambda outweighs the task's per-step reward a shorter episode
is worth more. It did so on Hopper with the state metric (r0 = 1.0 against five PPO members: lambda
rose to 2.0-4.9 and the members returned 783-1928 with training episodes of 270-360 steps;
benchmarks/REPRODUCTION.md, run 10). With offset 0 the term is ``lambda U >= 0``, a bonus for
distance like WSR's (whose official offset is 0 too), so staying alive is never penalised, while
lambda still rises until the member clears r0 on average: an adaptive WSR weight.

With ``--novelty-signal step`` ``U`` is each step's nearest-peer distance instead of the running
uniqueness, in the term and in the violation (:func:`~agents.methods.base.novelty_input` says why);
its mean over steps is at most the running form's, so the same r0 asks more.

Episodes are never ended by the constraint (``enforce=False``, as WSR and TNB): it is only
measured, and ``would_be_early_ratio`` says how often it would have ended them.

Settings (``--lagrange-init``, ``--lagrange-lr``, ``--lagrange-offset``; the guard's
``--lagrange-return-floor``, ``--lagrange-reference``, ``--lagrange-guard-start``): lambda starts at 0, so a
member starts as plain PPO and pays for novelty only once it violates the constraint, as in RCPO.
The step 0.05 per iteration: uniqueness is an action distance of order r0 (0.6 to 1.3 on the
paper's tasks), so a member that stays 0.5 below r0 raises lambda by 0.025 an iteration and
reaches WSR's weight 0.5 in 20 iterations (40k steps of a 1M budget), fast enough to act within
a run and slow enough not to swamp the task reward after one bad batch.

**The return guard** (``--lagrange-return-floor f --lagrange-reference PPO_RUN``, off by default).
Short of r0 the multiplier buys distance with whatever return it costs: on Hopper with the state
metric and seeded PPO peers it rose to 9-15 and four members of five ended in gaits that creep or
fall (benchmarks/REPRODUCTION.md, run 16). The guard puts the return first. After each iteration
the member's rolling training return ``R`` (the mean of its last 5 iterations' mean episode
returns, the success rule's window) is compared with ``f x R_ref(t)``, where ``R_ref(t)`` is the
reference PPO run's members' mean rolling training return at the same step ``t``
(:class:`~agents.methods.return_guard.ReturnCurve`). Below that floor the multiplier shrinks by the
shortfall,

    ``lambda <- lambda x (1 - min(1, (f R_ref - R) / (f R_ref)))``,

instead of following r0's violation, so the member is pulled back to the task while it falls
behind PPO and pushed away from its peers while it keeps up. ``metrics.csv``'s ``return_floor``
column logs ``f x R_ref(t)`` each iteration (empty with the guard off; logged before the start
step too, where it does not bind); a positive floor is the only one that can bind, so iterations
where ``R_ref`` is 0 or less leave the ordinary rule in place. So do iterations before
``--lagrange-guard-start`` (a step count, default 0): early returns are mostly seed luck (PPO's own
seeds are behind their mean curve in about half their iterations), and a guard that binds from the
first iteration cut a warm multiplier from 3.0 to 0.6-2.0 within five. r0 then says how far to
push, and ``f`` how much return that may cost (``f = 1``: none against PPO's average seed). The
reference must be of the member's task: a run directory's (or its ``metrics.csv``'s)
``run_config.json`` is read for its ``env`` when there is one.

Its state (lambda, and under the guard the last 5 iteration returns) is saved in checkpoints and
restored on resume, logged per iteration as ``metrics.csv``'s ``lagrange_multiplier`` (after that
iteration's update) and recorded in the member's metadata (``method_state``) when it is frozen,
with the guard's reference path, its SHA-256 and the member's last rolling return. A run started
before the offset existed trained with ``U - r0``; its ``run_config.json`` is read so
(``lagrange_offset: "r0"``), and resuming it needs ``--lagrange-offset r0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .base import OFFSET_R0, Method, MethodContext, MethodHooks, StepSignals, check_offset, novelty_input, parse_offset
from .return_guard import ReturnCurve, RollingReturn

__all__ = ["METHODS", "LagrangianSettings", "LagrangianHooks"]


def parse_steps(text: str) -> int:
    """A whole number of steps >= 0 from the command line, written as an integer or, as JSON and
    papers write step counts, a whole float (``200000``, ``2e5``)."""
    try:
        value = int(text)
    except ValueError:
        try:
            number = float(text)
        except ValueError:
            number = math.nan
        if not math.isfinite(number) or not number.is_integer():
            raise ValueError(f"expected a whole number of steps like 200000 or 2e5, got {text!r}") from None
        value = int(number)
    if value < 0:
        raise ValueError(f"expected a number of steps >= 0, got {text!r}")
    return value


@dataclass(frozen=True)
class LagrangianSettings:
    """The multiplier's start and step, the reward's offset and the return guard (``train_population
    --lagrange-init``, ``--lagrange-lr``, ``--lagrange-offset``, ``--lagrange-return-floor``,
    ``--lagrange-reference``, ``--lagrange-guard-start``)."""

    lagrange_init: float = field(default=0.0, metadata={
        "help": "Lagrangian IPD: the multiplier lambda at the start of each member (>= 0; 0: start as plain PPO)"})
    lagrange_lr: float = field(default=0.05, metadata={
        "help": "Lagrangian IPD: lambda's step per iteration, times the mean violation r0 - U (> 0)"})
    lagrange_offset: float | str = field(default=0.0, metadata={
        "help": "Lagrangian IPD: subtracted from U in the reward's term lambda (U - offset): 0 rewards distance "
                "and never pays a learner to end its episode; 'r0' is constrained RL's margin U - r0, which does "
                "once lambda outweighs the task's per-step reward",
        "parse": parse_offset, "metavar": "X|r0"})
    lagrange_return_floor: float = field(default=0.0, metadata={
        "help": "Lagrangian IPD: the return guard's fraction f: while the member's rolling training return is "
                "below f times the reference PPO run's at the same step, lambda shrinks by the shortfall "
                "instead of rising (0: no guard; needs --lagrange-reference)", "metavar": "F"})
    lagrange_reference: str = field(default="", metadata={
        "help": "Lagrangian IPD: the return guard's reference, a plain-PPO run directory or its metrics.csv "
                "(its members' mean rolling training return by step)", "metavar": "PATH"})
    lagrange_guard_start: int = field(default=0, metadata={
        "help": "Lagrangian IPD: the step from which the return guard may bind (0: from the first iteration); "
                "before it lambda follows r0's violation alone, so early returns, which are mostly seed luck, "
                "do not erase it (a whole number: 200000 or 2e5)", "parse": parse_steps, "metavar": "STEPS"})

    def __post_init__(self) -> None:
        check_offset(self.lagrange_offset, "--lagrange-offset")
        floor = self.lagrange_return_floor
        if isinstance(floor, bool) or not isinstance(floor, (int, float)) or not math.isfinite(floor) or floor < 0:
            raise ValueError(f"--lagrange-return-floor must be a finite number >= 0, got {floor!r}")
        if not isinstance(self.lagrange_reference, str):
            raise ValueError(f"--lagrange-reference must be a path, got {self.lagrange_reference!r}")
        if floor > 0 and not self.lagrange_reference:
            raise ValueError("--lagrange-return-floor needs --lagrange-reference: the plain-PPO run whose "
                             "training curve the floor is a fraction of")
        if self.lagrange_reference and floor == 0:
            raise ValueError("--lagrange-reference is the return guard's: give --lagrange-return-floor F > 0 "
                             "with it, or leave it out")
        start = self.lagrange_guard_start
        if isinstance(start, float) and start.is_integer():  # JSON's 2e5 is a whole number too
            start = int(start)
            object.__setattr__(self, "lagrange_guard_start", start)
        if isinstance(start, bool) or not isinstance(start, int) or start < 0:
            raise ValueError(f"--lagrange-guard-start must be a whole number of steps >= 0, got {start!r}")
        if start and floor == 0:
            raise ValueError("--lagrange-guard-start is the return guard's: give --lagrange-return-floor F > 0 "
                             "and --lagrange-reference with it, or leave it out")
        for name, value, low in (("lagrange_init", self.lagrange_init, "0"), ("lagrange_lr", self.lagrange_lr, "0")):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"--{name.replace('_', '-')} must be a finite number, got {value!r}")
        if self.lagrange_init < 0:
            raise ValueError(f"--lagrange-init must be >= 0, got {self.lagrange_init}")
        if self.lagrange_lr <= 0:
            raise ValueError(f"--lagrange-lr must be > 0, got {self.lagrange_lr}")

    def check_inputs(self, env: str | None = None, steps: int | None = None, batch: int | None = None) -> None:
        """Read the return guard's reference (when the guard is on), so that a run refuses a missing or
        unusable file, or one of another task, before it trains anything; and refuse a start step
        after which no iteration could train with what the guard does.

        :param env: the run's task; compared with the reference run's where that is recorded.
        :param steps: each member's environment steps (whole iterations).
        :param batch: the steps of one iteration.
        :raises ValueError: naming the file and what is wrong with it, or the start step.
        """
        if steps and batch and self.lagrange_guard_start > steps - batch:
            # lambda set after the iteration at step s trains the next one: the last that counts is at steps - batch
            raise ValueError(f"--lagrange-guard-start {self.lagrange_guard_start} is after step {steps - batch}, the "
                             f"last whose lambda still trains (the member has {steps} steps in iterations of "
                             f"{batch}): the guard would change nothing")
        if self.lagrange_return_floor > 0:
            curve = ReturnCurve.from_metrics(self.lagrange_reference)
            if env is not None and curve.task is not None and curve.task != env:
                raise ValueError(f"--lagrange-reference {self.lagrange_reference} trained on {curve.task}, not {env}: "
                                 "the guard compares a member with plain PPO on its own task")


class LagrangianHooks(MethodHooks):
    """One member's multiplier: the reward's weight of ``U - offset``, raised by violations of ``U >= r0``.

    :param threshold: r0.
    :param settings: lambda's start and step, and the reward's offset (``"r0"``: the threshold).
    :param signal: what ``U`` is, in the reward's term and the violation alike (``--novelty-signal``):
        ``"running"``, the running uniqueness; ``"step"``, each step's nearest-peer distance, so the
        constraint is on the mean over steps of that distance.
    :param reference: the return guard's curve (read from ``settings.lagrange_reference`` when
        ``None`` and the guard is on).
    """

    def __init__(self, threshold: float, settings: LagrangianSettings, signal: str = "running",
                 reference: ReturnCurve | None = None):
        super().__init__()
        self.floor_fraction = float(settings.lagrange_return_floor)
        if self.floor_fraction > 0 and reference is None:
            reference = ReturnCurve.from_metrics(settings.lagrange_reference)
        self.reference = reference if self.floor_fraction > 0 else None
        self.rolling = RollingReturn()
        self.guard_start = int(settings.lagrange_guard_start)
        self._floor = math.nan  # f x R_ref at the last iteration's step
        self._step = 0  # the last iteration's global step
        self.signal = signal
        self.threshold = float(threshold)
        self.offset = self.threshold if settings.lagrange_offset == OFFSET_R0 else float(settings.lagrange_offset)
        self.lr = float(settings.lagrange_lr)
        self.multiplier = float(settings.lagrange_init)
        self._margin_sum = 0.0  # of r0 - U over this iteration's steps with a finite U
        self._margin_count = 0

    def streams(self, step: StepSignals) -> Sequence[np.ndarray]:
        u = novelty_input(step, self.signal)
        finite = np.isfinite(u)
        if finite.any():
            self._margin_sum += float((self.threshold - u[finite]).sum())
            self._margin_count += int(finite.sum())
        if self.multiplier == 0.0:
            return [step.reward]
        term = np.where(finite, u - self.offset, 0.0)
        return [step.reward + self.multiplier * term]

    def record_iteration(self, episodes: Mapping[str, float], global_step: int) -> None:
        if self.reference is None:
            return
        self.rolling.add(float(episodes.get("episode_return_mean", math.nan)))
        self._floor = self.floor_fraction * self.reference.at(global_step)
        self._step = int(global_step)

    def end_iteration(self) -> dict[str, float]:
        own = self.rolling.value
        binds = self._floor > 0 and self._step >= self.guard_start
        if binds and math.isfinite(own) and own < self._floor:
            self.multiplier *= 1.0 - min(1.0, (self._floor - own) / self._floor)
        elif self._margin_count:
            violation = self._margin_sum / self._margin_count
            self.multiplier = max(0.0, self.multiplier + self.lr * violation)
        self._margin_sum, self._margin_count = 0.0, 0
        metrics = {"lagrange_multiplier": self.multiplier}
        if self.reference is not None:
            metrics["return_floor"] = self._floor
        return metrics

    def state_dict(self) -> dict[str, Any]:
        state: dict[str, Any] = {"lagrange_multiplier": self.multiplier}
        if self.reference is not None:
            state["recent_returns"] = list(self.rolling.recent)
        return state

    def metadata(self) -> dict[str, Any]:
        record: dict[str, Any] = {"lagrange_multiplier": self.multiplier}
        if self.reference is not None:  # which curve the member kept up with, and where it ended
            record.update(return_floor_fraction=self.floor_fraction, return_guard_start=self.guard_start,
                          return_reference=self.reference.source,
                          return_reference_sha256=self.reference.sha256, rolling_return=self.rolling.value)
        return record

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.multiplier = float(state["lagrange_multiplier"])
        self.rolling = RollingReturn(state.get("recent_returns", ()))
        self._margin_sum, self._margin_count = 0.0, 0


def _hooks(context: MethodContext) -> MethodHooks:
    return LagrangianHooks(context.threshold, context.settings or LagrangianSettings(), context.shaping.novelty_signal)


METHODS = (
    Method(
        name="lagrangian",
        summary="reward r + lambda (U - offset), lambda >= 0 raised each iteration by the mean violation r0 - U",
        role="multiplier",
        has_peers=True,
        enforce=False,
        hooks=_hooks,
        settings=LagrangianSettings,
        metrics=("lagrange_multiplier", "return_floor"),
    ),
)
