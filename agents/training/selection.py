"""Which iteration's policy a member keeps: the best by the official score, or the last.

The official score is ``mean_return x (1 - early_ratio)``. It is taken over a trailing window
of whole finished episodes (at least ``min_steps`` steps and ``min_episodes`` episodes, see
:func:`~agents.evaluation.measures.window_score`), not over one iteration: a PPO iteration of
2048 steps often finishes one or two episodes, and a checkpoint picked on one lucky episode
says little about the policy.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable

from ipd_zoo.peers import FrozenMLP

from ..evaluation.measures import WindowScore, window_score

__all__ = ["BestIteration", "WINDOW_KEYS"]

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
        self.recent.append({key: _plain(metrics[key]) for key in WINDOW_KEYS})
        scored = self.window(partial=False)
        if scored is None:
            return None
        # The next window never reaches further back than this one did.
        self.recent = [r for r in self.recent if r["iteration"] >= scored.first_iteration]
        if self.best is None or scored.score > self.best["score"]:
            self.best = {
                "score": scored.score,
                "policy": freeze(),
                "iteration": int(metrics["iteration"]),
                "metrics": dict(metrics),
                "window": dataclasses.asdict(scored),
            }
        return scored

    def window(self, partial: bool = True) -> WindowScore | None:
        """The window ending at the latest iteration (with ``partial``, as filled as it can be)."""
        if not self.recent:
            return None
        return window_score(
            self.recent, len(self.recent) - 1, min_steps=self.min_steps, min_episodes=self.min_episodes, partial=partial
        )

    def choose(self, select: str, last_policy: FrozenMLP) -> tuple[FrozenMLP, dict[str, Any] | None]:
        """The policy to keep and its selection record (``None`` for the last policy).

        :param select: ``"best"`` or ``"last"``; ``"best"`` falls back to the last policy when no
            window was ever filled (a run shorter than one window).
        :param last_policy: the policy at the end of training.
        """
        if select == "best" and self.best is not None:
            return self.best["policy"], self.best
        return last_policy, None


def _plain(value: Any) -> float:
    value = float(value)
    return value if math.isfinite(value) else math.nan
