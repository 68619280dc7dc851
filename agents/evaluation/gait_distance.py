"""How far apart two members' gaits are: a distance between their gait descriptors.

The state distance (:mod:`agents.evaluation.state_distance`) says whether two members visit
different states; two hoppers in slightly different postures already do. The gait descriptors
(:mod:`agents.evaluation.gait`: foot contact, torso height and pitch, forward velocity, stride
frequency) say *how* each moves, so their distance is closer to what a person sees in the
behaviour map and the motion strips.

The distance between members ``i`` and ``j`` is the Euclidean distance between their descriptor
vectors, each descriptor divided by its standard deviation over the members given (every member
of a task in the report). The spread of all the members, not PPO's alone, sets the scale: a
descriptor that one population holds fixed (every PPO member's stride at the same frequency bin)
would otherwise make any difference in it infinite. The price: the scale, and so a ratio to PPO's,
depends on which populations are measured together (a member that falls stretches it for every
member), so compare gait ratios within one report, or between reports of the same populations. A
descriptor missing (``None`` or NaN) for any member, or with no spread beyond round-off, is left
out, and the result names what was used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

__all__ = ["GaitDistances", "gait_distance_matrix"]

#: A descriptor whose std over the members is below this fraction of its size does not vary.
_RELATIVE_SPREAD = 1e-9


@dataclass(frozen=True)
class GaitDistances:
    """What :func:`gait_distance_matrix` computed."""

    distances: np.ndarray  #: ``(N, N)``, symmetric, 0 on the diagonal
    names: tuple[str, ...]  #: the descriptors used, in order
    scale: np.ndarray  #: each used descriptor's standard deviation over the members (ddof 0)
    left_out: tuple[str, ...]  #: descriptors some member lacks, or that do not vary


def _finite(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _varies(values: np.ndarray) -> bool:
    """Whether the values spread by more than round-off (a std of 1e-17 would make last digits count)."""
    return bool(values.std() > _RELATIVE_SPREAD * max(float(np.abs(values).max()), 1.0))


def gait_distance_matrix(descriptors: Sequence[Mapping[str, float | None] | None]) -> GaitDistances | None:
    """The standardised descriptor distance between every two members (see the module's text).

    :param descriptors: each member's descriptors (``None``: not measured).
    :returns: ``None`` when a member has no descriptors, or no descriptor is usable.
    """
    measured = [d for d in descriptors if d]
    if len(measured) < 2 or len(measured) < len(descriptors):
        return None
    names = list(dict.fromkeys(k for d in measured for k in d))
    usable, left_out = [], []
    for name in names:
        values = [d.get(name) for d in measured]
        if all(_finite(v) for v in values) and _varies(np.asarray(values, dtype=np.float64)):
            usable.append(name)
        else:
            left_out.append(name)
    if not usable:
        return None
    x = np.array([[float(d[name]) for name in usable] for d in measured])
    scale = x.std(axis=0)
    z = x / scale
    distances = np.sqrt(((z[:, None, :] - z[None, :, :]) ** 2).sum(axis=-1))
    return GaitDistances(distances, tuple(usable), scale, tuple(left_out))
