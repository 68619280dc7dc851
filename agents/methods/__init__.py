"""The population methods, one module each, found by the registry: adding a method is one new file.

Each module in this package (other than :mod:`~agents.methods.base` and :mod:`~agents.methods.roles`) declares ``METHODS``, a
tuple of :class:`~agents.methods.base.Method` entries; :data:`METHODS` collects them, the
paper's (:mod:`~agents.methods.builtin`: ppo, ipd, wsr, tnb) first, then the others by module
name (:mod:`~agents.methods.lagrangian`). An entry owns everything the method changes: its
reward streams, gradient step, iteration-end step, state (saved with checkpoints), settings
(``train_population`` flags), ``metrics.csv`` columns and its role for the report. See
``docs/mechanics.md``, "Adding a method".
"""

from __future__ import annotations

import importlib
import pkgutil

from .base import ROLES, Method, MethodContext, MethodHooks, ShapingSettings, StepSignals, novelty, novelty_input, NOVELTY_SIGNALS

__all__ = [
    "METHODS",
    "PAPER_METHODS",
    "ROLES",
    "Method",
    "MethodContext",
    "MethodHooks",
    "ShapingSettings",
    "StepSignals",
    "get_method",
    "method_metrics",
    "novelty",
    "novelty_input",
    "NOVELTY_SIGNALS",
]


#: Modules of this package that declare no methods: the entries' types, and the roles the report reads.
_NOT_METHODS = ("base", "roles")


def _discover() -> dict[str, Method]:
    names = sorted(m.name for m in pkgutil.iter_modules(__path__) if m.name not in _NOT_METHODS)
    found: dict[str, Method] = {}
    for module in sorted(names, key=lambda n: (n != "builtin", n)):
        for method in getattr(importlib.import_module(f".{module}", __name__), "METHODS", ()):
            if method.name in found:
                raise ValueError(f"method {method.name!r} is declared twice (agents.methods.{module})")
            found[method.name] = method
    return found


#: Every method by name, the paper's first.
METHODS: dict[str, Method] = _discover()
#: The paper's methods, which ``ipd-reproduce`` runs by default.
PAPER_METHODS: tuple[str, ...] = tuple(m.name for m in METHODS.values() if m.paper)


def method_metrics() -> list[str]:
    """Every method's ``metrics.csv`` columns, in registry order (each is empty for the other methods)."""
    return [column for m in METHODS.values() for column in m.metrics]


def get_method(name: str) -> Method:
    """The method called ``name``, or a ``ValueError`` naming the known ones.

    :param name: a key of :data:`METHODS`, e.g. ``"ipd"``.
    """
    try:
        return METHODS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown method {name!r}; expected one of {', '.join(METHODS)}") from None
