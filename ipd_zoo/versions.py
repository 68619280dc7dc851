"""The versions of the packages that decide what a run computes, for the records a run writes.

A seed makes a run repeatable only on the same physics and numerics: mujoco changes the
trajectories, numpy and torch the floating-point results, and so does the CPU. torch (and the
MKL it calls) picks its kernels by the vector instructions the CPU has, so the same seed on an
AVX-512 Intel Xeon and on an AVX2 AMD EPYC gives updates that differ in the last bits from the
first iteration, and a 500k-step Hopper run can end elsewhere (benchmarks/RESULTS.md, 6f).
``summary.json`` and each frozen member record all of these so that a figure can be traced to
the installation and the kind of machine that produced it.
"""

from __future__ import annotations

import platform
import sys
from importlib import metadata
from pathlib import Path

__all__ = ["RECORDED_PACKAGES", "cpu_model", "installed_versions"]

#: The distributions whose versions a run records (those absent are recorded as ``None``).
RECORDED_PACKAGES: tuple[str, ...] = ("ipd-zoo", "mujoco", "gymnasium", "pettingzoo", "numpy", "torch")


def installed_versions() -> dict[str, str | None]:
    """``{"python": ..., "mujoco": ..., ..., "cpu": ...}``: Python's version, each recorded
    package's, the CPU's model and, where torch is loaded, the vector instructions its kernels use
    (``torch_cpu_capability``, e.g. ``AVX2``).

    A package that is not installed (torch, for the environment side alone) maps to ``None``.
    """
    found: dict[str, str | None] = {"python": platform.python_version()}
    for name in RECORDED_PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    found["cpu"] = cpu_model()
    torch = sys.modules.get("torch")  # only where a learner runs: the environment side never imports torch
    if torch is not None:
        found["torch_cpu_capability"] = torch.backends.cpu.get_cpu_capability()
    return found


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else what :mod:`platform` knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()
