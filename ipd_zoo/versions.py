"""The versions of the packages that decide what a run computes, for the records a run writes.

A seed makes a run repeatable only on the same physics and numerics: mujoco changes the
trajectories, numpy and torch the floating-point results. ``summary.json`` and each frozen
member record these so that a figure can be traced to the installation that produced it.
"""

from __future__ import annotations

import platform
from importlib import metadata

__all__ = ["RECORDED_PACKAGES", "installed_versions"]

#: The distributions whose versions a run records (those absent are recorded as ``None``).
RECORDED_PACKAGES: tuple[str, ...] = ("ipd-zoo", "mujoco", "gymnasium", "pettingzoo", "numpy", "torch")


def installed_versions() -> dict[str, str | None]:
    """``{"python": ..., "mujoco": ..., ...}``: Python's version and each recorded package's.

    A package that is not installed (torch, for the environment side alone) maps to ``None``.
    """
    found: dict[str, str | None] = {"python": platform.python_version()}
    for name in RECORDED_PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    return found
