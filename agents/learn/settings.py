"""Settings are dataclass fields on every floor (PPO's, a run's, a method's): a field's default."""

from __future__ import annotations

from dataclasses import MISSING, Field
from typing import Any

__all__ = ["field_default"]


def field_default(f: Field) -> Any:
    """A dataclass field's default, calling its ``default_factory`` when it has one.

    :param f: the field.
    """
    return f.default_factory() if f.default_factory is not MISSING else f.default
