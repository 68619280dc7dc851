"""The paper's numbers, in one table: per task family, its threshold r0, budget and actor sizes.

Everything that uses them (the default ``--threshold``, ``ipd-reproduce``'s ``paper`` preset
and ``--timesteps paper``) reads them from :data:`PAPER`, and task ids become families through
:func:`family` alone.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PaperTask", "PAPER", "OFFICIAL_CRITIC_HIDDEN", "FALLBACK_THRESHOLD", "family"]


@dataclass(frozen=True)
class PaperTask:
    """What the paper (and its official implementation) sets for one task family."""

    threshold: float
    """r0 for its networks (Appendix D)"""
    budget: int
    """environment steps per member"""
    hidden: tuple[int, ...]
    """the actor's hidden sizes"""


#: By task family (:func:`family`).
PAPER: dict[str, PaperTask] = {
    "Hopper": PaperTask(threshold=0.6, budget=1_000_000, hidden=(32, 10)),
    "Walker2d": PaperTask(threshold=1.1, budget=1_600_000, hidden=(32, 64)),
    "HalfCheetah": PaperTask(threshold=1.3, budget=3_000_000, hidden=(32, 256)),
}
#: The critic's hidden sizes in the official implementation, on every task.
OFFICIAL_CRITIC_HIDDEN = (64, 64)
#: r0 for task families the paper did not train on.
FALLBACK_THRESHOLD = 0.5


def family(task: str) -> str:
    """``Hopper-v5`` -> ``Hopper``.

    :param task: a Gymnasium id.
    """
    return task.split("-")[0]
