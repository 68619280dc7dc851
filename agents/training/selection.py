"""Which iteration's policy a member keeps: the best by the official score, the best by a
deterministic evaluation, or the last.

The official score is ``mean_return x (1 - early_ratio)``. It is taken over a trailing window
of whole finished episodes (at least ``min_steps`` steps and ``min_episodes`` episodes, see
:func:`~agents.evaluation.measures.window_score`), not over one iteration: a PPO iteration of
2048 steps often finishes one or two episodes, and a checkpoint picked on one lucky episode
says little about the policy.

That score rates the *sampled* policy. A member is kept and judged by its *mean* action, and the
two can part: a stochastic policy can hop at 1700 while its mean action falls within 130 steps
at every evaluation (benchmarks/RESULTS.md, 6h and 6i). :class:`BestEvaluated` (``--select
eval``) therefore plays the mean action itself every few iterations and keeps the best.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

from ipd_zoo.peers import FrozenMLP

from ..evaluation.measures import WindowScore, window_score

__all__ = ["BestIteration", "BestEvaluated", "WINDOW_KEYS"]

#: The metrics a window is computed from.
WINDOW_KEYS = ("iteration", "episodes", "episode_return_mean", "episode_length_mean", "early_ratio")


class BestIteration:
    """The best-scoring iteration so far, its frozen policy included; checkpointed as plain data.

    :param saved: :meth:`state` from a checkpoint (``None`` to start afresh).
    :param min_steps: steps of whole episodes a score must rest on.
    :param min_episodes: episodes a score must rest on.
    """

    def __init__(self, saved: dict[str, Any] | None = None, *, min_steps: int = 2048, min_episodes: int = 10):
        saved = saved or {}
        self.best: dict[str, Any] | None = saved.get("best")
        self.recent: list[dict[str, float]] = list(saved.get("recent", []))
        self.min_steps, self.min_episodes = min_steps, min_episodes

    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps: the best iteration and the rows its next window may need."""
        return {"best": self.best, "recent": self.recent}

    def offer(self, metrics: dict[str, float], freeze: Callable[[], FrozenMLP]) -> WindowScore | None:
        """Score this iteration's policy over its window; keep it if it is the best so far.

        :param metrics: the iteration's metrics.
        :param freeze: returns the current policy as a :class:`FrozenMLP`; called only for a new best.
        :returns: the window score, or ``None`` while the window cannot be filled.
        """
        scored = self._record(metrics)
        if scored is not None and (self.best is None or scored.score > self.best["score"]):
            self._keep(scored.score, metrics, freeze(), scored)
        return scored

    def _record(self, metrics: dict[str, float]) -> WindowScore | None:
        """Add the iteration's row; the full window ending at it (``None`` while it cannot be filled)."""
        self.recent.append({key: _plain(metrics[key]) for key in WINDOW_KEYS})
        scored = self.window(partial=False)
        if scored is not None:
            # The next window never reaches further back than this one did.
            self.recent = [r for r in self.recent if r["iteration"] >= scored.first_iteration]
        return scored

    def _keep(self, score: float, metrics: dict[str, float], policy: FrozenMLP, window: WindowScore | None,
              **extra: Any) -> None:
        self.best = {
            "score": score,
            "policy": policy,
            "iteration": int(metrics["iteration"]),
            "metrics": dict(metrics),
            "window": dataclasses.asdict(window) if window is not None else None,
            **extra,
        }

    def window(self, partial: bool = True) -> WindowScore | None:
        """The window ending at the latest iteration (with ``partial``, as filled as it can be)."""
        if not self.recent:
            return None
        return window_score(
            self.recent, len(self.recent) - 1, min_steps=self.min_steps, min_episodes=self.min_episodes, partial=partial
        )

    def choose(self, select: str, last_policy: FrozenMLP) -> tuple[FrozenMLP, dict[str, Any] | None]:
        """The policy to keep and its selection record (``None`` for the last policy).

        :param select: ``"best"``, ``"eval"`` or ``"last"``; the first two fall back to the last
            policy when nothing was ever scored (a run shorter than one window).
        :param last_policy: the policy at the end of training.
        """
        if select != "last" and self.best is not None:
            return self.best["policy"], self.best
        return last_policy, None


class BestEvaluated(BestIteration):
    """The iteration whose mean action scores best on the task (``--select eval``).

    On a schedule (every ``every`` iterations from ``start`` on, and always at ``last``) the
    current policy's mean action plays ``episodes`` episodes of the plain task, on seeds of their
    own (``seed``; the member's final evaluation uses others, so the figure it reports is not
    the one it was picked on). The score is their mean return x (1 - early_ratio). On the plain
    task the early ratio is that of the training window, so for a method with peers a policy the
    constraint keeps ending still scores low. Played under the constraint, with the peers
    watching (``--select-under-constraint``), the episodes carry their own: the mean action is
    then judged by the rule it trained under, where the training window judges only the sampled
    actions. The evaluation draws nothing from the learner's random streams: training is the
    same, row for row, as under ``--select best``.

    :param saved: :meth:`state` from a checkpoint (``None`` to start afresh).
    :param evaluate: ``(policy) -> mean return`` of its deterministic episodes on the plain task,
        or ``(policy) -> (mean return, early ratio)`` of episodes played under the constraint.
    :param every: iterations between evaluations.
    :param start: the first iteration evaluated.
    :param last: the run's last iteration (always evaluated).
    """

    def __init__(self, saved: dict[str, Any] | None = None, *,
                 evaluate: Callable[[FrozenMLP], float | tuple[float, float]],
                 every: int, start: int, last: int, min_steps: int = 2048, min_episodes: int = 10):
        super().__init__(saved, min_steps=min_steps, min_episodes=min_episodes)
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.evaluate, self.every, self.start, self.last = evaluate, every, max(1, start), last

    def due(self, iteration: int) -> bool:
        """Whether ``iteration``'s policy is evaluated."""
        return iteration == self.last or (iteration >= self.start and (iteration - self.start) % self.every == 0)

    def offer(self, metrics: dict[str, float], freeze: Callable[[], FrozenMLP]) -> WindowScore | None:
        """Record the iteration; on schedule, evaluate its mean action and keep it if it is the best.

        :returns: the (training) window score, or ``None`` while the window cannot be filled.
        """
        scored = self._record(metrics)
        if not self.due(int(metrics["iteration"])):
            return scored
        window = scored or self.window(partial=True)
        policy = freeze()
        played = self.evaluate(policy)
        extra: dict[str, float] = {}
        if isinstance(played, tuple):  # under the constraint: the episodes' own early ratio
            eval_return, early = float(played[0]), float(played[1])
            extra["eval_early_ratio"] = early
        else:
            eval_return = float(played)
            early = window.early_ratio if window is not None and math.isfinite(window.early_ratio) else 0.0
        score = eval_return * (1.0 - early)
        # Under the constraint every evaluation of a member that never gets away from its peers
        # scores 0; the one whose episodes ran longest before the cut is kept, not the first.
        tied = bool(extra) and self.best is not None and score == self.best["score"] \
            and eval_return > self.best.get("eval_return", -math.inf)
        if self.best is None or score > self.best["score"] or tied:
            self._keep(score, metrics, policy, window, eval_return=eval_return, **extra)
        return scored


def _plain(value: Any) -> float:
    value = float(value)
    return value if math.isfinite(value) else math.nan
