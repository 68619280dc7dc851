"""Which iteration's policy a member keeps: the best by the official score, or the last."""

from __future__ import annotations

import math
from typing import Any

from ipd_zoo.peers import FrozenMLP

__all__ = ["selection_score", "BestIteration"]


def selection_score(metrics: dict[str, float]) -> float | None:
    """The official rule: mean return x (1 - early ratio), on the iteration's finished episodes.

    :param metrics: one iteration's metrics; ``None`` when it finished no episode.
    """
    ret, early = metrics["episode_return_mean"], metrics["early_ratio"]
    if not (math.isfinite(ret) and math.isfinite(early)):
        return None
    return ret * (1.0 - early)


class BestIteration:
    """The best-scoring iteration so far, its frozen policy included; checkpointed as a plain dict.

    :param saved: the dict from a checkpoint (``None`` to start afresh).
    """

    def __init__(self, saved: dict[str, Any] | None = None):
        self.best = saved

    def offer(self, metrics: dict[str, float], freeze) -> None:
        """Keep this iteration if it scores higher; ``freeze()`` is called only then.

        :param metrics: the iteration's metrics.
        :param freeze: returns the current policy as a :class:`FrozenMLP`.
        """
        score = selection_score(metrics)
        if score is not None and (self.best is None or score > self.best["score"]):
            self.best = {"score": score, "policy": freeze(), "iteration": metrics["iteration"], "metrics": metrics}

    def choose(self, select: str, last_policy: FrozenMLP) -> tuple[FrozenMLP, dict[str, Any] | None]:
        """The policy to keep and the metrics of its iteration (``None`` for the last one).

        :param select: ``"best"`` or ``"last"``.
        :param last_policy: the policy at the end of training.
        """
        if select == "best" and self.best is not None:
            return self.best["policy"], self.best["metrics"]
        return last_policy, None
