"""Argument types shared by the command-line programs (light: importing this loads no torch)."""

from __future__ import annotations

import argparse
import json

__all__ = ["positive_int", "json_object"]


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
