"""A grid's method flags: ``--novelty-signal`` and ``--method-settings``, checked and normalised.

Both are written to ``grid.json`` only when they ask for something other than the defaults, so a
grid begun without them resumes as it was, and the same grid spelt with its defaults (``--novelty-signal
running``, ``'{"lagrangian": {}}'``) is the same grid.
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..methods import METHODS
from ..methods.base import NOVELTY_SIGNALS
from ..methods.roles import signal_methods, uses_novelty_signal
from .errors import GridError

__all__ = ["check_method_settings", "check_novelty_signal"]

#: The signal a population gets when the grid names none.
DEFAULT_SIGNAL = NOVELTY_SIGNALS[0]


def check_novelty_signal(signal: str | None, methods: Sequence[str]) -> str | None:
    """``--novelty-signal``: one of :data:`~agents.methods.base.NOVELTY_SIGNALS`, for a grid with a
    method that has a novelty term; ``None`` for the default.

    :param signal: the flag's value (``None``: not given).
    :param methods: the grid's methods.
    :raises GridError: an unknown signal, or no method of the grid uses one.
    """
    if signal is None:
        return None
    if signal not in NOVELTY_SIGNALS:
        raise GridError(f"--novelty-signal must be one of {', '.join(NOVELTY_SIGNALS)}, got {signal!r}")
    if not any(uses_novelty_signal(m) for m in methods):
        raise GridError(f"--novelty-signal changes the novelty term of {', '.join(signal_methods())}: "
                        "none of them is in --methods")
    return None if signal == DEFAULT_SIGNAL else signal


def check_method_settings(given: Any, methods: Sequence[str], tasks: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``--method-settings``: each key a method of the grid that has settings of its own, each value
    fields of its settings class (:attr:`agents.methods.Method.settings`) that it accepts.

    Returned in JSON types without the fields left at their defaults (a method with none left is
    dropped), so ``grid.json`` holds what differs. A path among them (a field whose flag takes a
    ``PATH``) must be absolute, since each population's worker reads it, and serves one task only.

    :param given: the parsed JSON object.
    :param methods: the grid's methods.
    :param tasks: the grid's tasks.
    :raises GridError: naming the method and the setting.
    """
    if not isinstance(given, Mapping):
        raise GridError(f"--method-settings must map method names to their settings, got {given!r}")
    out: dict[str, dict[str, Any]] = {}
    for name, values in given.items():
        if name not in methods:
            raise GridError(f"--method-settings names {name!r}, which is not in --methods ({', '.join(methods)})")
        settings = METHODS[name].settings
        if settings is None:
            raise GridError(f"--method-settings: method {name} has no settings of its own")
        if not isinstance(values, Mapping):
            raise GridError(f"--method-settings: {name}'s settings must be a JSON object, got {values!r}")
        known = {f.name: f for f in fields(settings)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise GridError(f"--method-settings: {name} has no setting {', '.join(map(repr, unknown))} "
                            f"(its settings: {', '.join(sorted(known))})")
        try:
            defaults = settings()
            built = settings(**values)  # its checks may also normalise a value (JSON's 2e5 is 200000)
        except ValueError as exc:
            raise GridError(f"--method-settings: {name}: {exc}") from None
        for key, value in values.items():
            if known[key].metadata.get("metavar") == "PATH" and value:
                _check_path(name, key, value, tasks)
        differ = {k: getattr(built, k) for k in values if getattr(built, k) != getattr(defaults, k)}
        if differ:
            out[name] = json.loads(json.dumps(differ))
    return out


def _check_path(method: str, key: str, value: Any, tasks: Sequence[str]) -> None:
    if not Path(str(value)).is_absolute():
        raise GridError(f"--method-settings: {method}'s {key} {value!r} is relative: each population's worker "
                        "reads it, so give it absolute")
    if len(tasks) > 1:
        raise GridError(f"--method-settings: {method}'s {key} names one file for {len(tasks)} tasks "
                        f"({', '.join(tasks)}); train a grid per task")
