"""Shared by the ``test_interop_*`` modules: loading an example and checking its report.

The examples run at settings that make all three episode endings happen within a couple of
thousand steps (a lower ``threshold`` and ``start_step`` than the examples' defaults, and a
short ``max_cycles``), so each semantic check below has cases to bite on.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from types import ModuleType

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

#: settings every library test runs its example at
SETTINGS = dict(timesteps=2000, seed=0, num_peers=2, threshold=0.3, start_step=5, max_cycles=25)


def load_example(name: str) -> ModuleType:
    """Import ``examples/<name>.py`` as a module (the examples are scripts, not a package)."""
    if str(EXAMPLES) not in sys.path:
        sys.path.insert(0, str(EXAMPLES))
    return importlib.import_module(name)


def assert_semantics(report, *, distance_tol: float = 1e-9, min_steps: int = SETTINGS["timesteps"]) -> None:
    """What every library must preserve, as measured by ``examples/interop_check.summarize``.

    :param report: the example's ``InteropReport``
    :param distance_tol: how far a reported figure may be from the recomputed one (float32
        libraries store infos in single precision)
    :param min_steps: steps the run must have covered
    """
    assert report.steps >= min_steps, report
    # The peer figures are the frozen peers' own, measured from the deterministic action.
    assert report.max_distance_error <= distance_tol, report
    assert report.max_peer_action_error <= distance_tol, report
    # Every kind of ending happened, and each reached the library as what it is.
    assert report.constraint_terminations > 0, report
    assert report.task_terminations > 0, report
    assert report.truncations > 0, report
    assert report.bad_terminations == 0, report
    assert report.bad_truncations == 0, report
