"""Settings are dataclass fields on every floor (PPO's, a run's, a method's): a field's default."""

from __future__ import annotations

from dataclasses import MISSING, Field
from typing import Any

__all__ = ["field_default", "parse_sizes"]


def field_default(f: Field) -> Any:
    """A dataclass field's default, calling its ``default_factory`` when it has one.

    :param f: the field.
    """
    return f.default_factory() if f.default_factory is not MISSING else f.default


def parse_sizes(text: str) -> tuple[int, ...]:
    """Layer sizes typed as ``64,64``, or a ``ValueError`` saying what is wrong with them.

    :param text: comma-separated positive integers.
    """
    try:
        sizes = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ValueError(f"expected comma-separated sizes like 64,64, got {text!r}") from None
    if not sizes or any(s < 1 for s in sizes):
        raise ValueError(f"sizes must be positive, got {text!r}")
    return sizes
