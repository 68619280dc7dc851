"""Argument types shared by the command-line programs (light: importing this loads no torch)."""

from __future__ import annotations

import argparse
import json
from dataclasses import MISSING, Field
from typing import Any, Callable

__all__ = ["positive_int", "json_object", "argparse_type", "field_default"]


def positive_int(text: str) -> int:
    """An ``argparse`` type: an integer of at least 1, or a usage error naming what was typed."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def json_object(text: str) -> dict:
    """A JSON object typed on the command line (e.g. ``--ppo '{"ent_coef": 0.01}'``), or a
    ``ValueError`` saying what is wrong with it."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not valid JSON ({exc}): {text!r}") from None
    if not isinstance(value, dict):
        raise ValueError(f"expected a JSON object, got {text!r}")
    return value


def argparse_type(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """``parse`` with its ``ValueError`` turned into argparse's own one-line usage error."""

    def convert(text: str) -> Any:
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = getattr(parse, "__name__", "value")  # argparse names the type in its message
    return convert


def field_default(f: Field) -> Any:
    """A dataclass field's default, calling its ``default_factory`` when it has one."""
    return f.default_factory() if f.default_factory is not MISSING else f.default
