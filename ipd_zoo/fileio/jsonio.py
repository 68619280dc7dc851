"""JSON for the project's files: numpy values and tuples as plain JSON, non-finite floats as ``null``.

One helper for every JSON file the project writes (population store, run settings, summaries),
so they all agree on how a value is written.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any, Mapping

import numpy as np

__all__ = ["to_jsonable", "dumps"]


def to_jsonable(value: Any, where: str = "value") -> Any:
    """``value`` in plain JSON types, or a ``TypeError`` naming where the bad part is.

    numpy arrays and scalars become lists and Python numbers, tuples become lists, paths
    become strings, and ``nan``/``inf`` become ``None`` (strict JSON has no such numbers).

    :param value: what to convert (nested dicts and lists are converted throughout).
    :param where: how the error message names ``value`` (e.g. ``"member 'm0': metadata"``).
    """
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        out = {}
        for key, item in value.items():
            if not isinstance(key, str):
                raise TypeError(f"{where} has a non-string key {key!r}")
            out[key] = to_jsonable(item, f"{where}[{key!r}]")
        return out
    if isinstance(value, (list, tuple)):
        return [to_jsonable(item, f"{where}[{i}]") for i, item in enumerate(value)]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"{where} is a {type(value).__name__}, which cannot be written as JSON")


def dumps(value: Any, where: str = "value") -> bytes:
    """``value`` as indented, strict JSON (UTF-8, trailing newline), ready for an atomic write.

    :param value: anything :func:`to_jsonable` accepts.
    :param where: how an error names ``value``.
    """
    return (json.dumps(to_jsonable(value, where), indent=2, allow_nan=False) + "\n").encode("utf-8")
