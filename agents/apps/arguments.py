"""Argument types shared by the command-line programs (light: importing this loads no torch)."""

from __future__ import annotations

import argparse
import json
from dataclasses import Field
from dataclasses import fields as dataclass_fields
from typing import Any, Callable, Collection

from ..learn.settings import field_default, parse_sizes

__all__ = ["bounded_int", "positive_int", "non_negative_int", "json_object", "argparse_type", "add_field_flags", "given_fields"]


def bounded_int(minimum: int) -> Callable[[str], int]:
    """An ``argparse`` type: an integer of at least ``minimum``, or a usage error naming what was typed."""
    what = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value

    parse.__name__ = "positive_int" if minimum == 1 else f"int_from_{minimum}"
    return parse


#: An integer of at least 1 (``--members``, ``--snapshots``, ...).
positive_int = bounded_int(1)
#: An integer of at least 0.
non_negative_int = bounded_int(0)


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


def _optional_float(text: str) -> float | None:
    if text.lower() == "none":
        return None
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"expected a number or 'none', got {text!r}") from None


#: How a dataclass field's (string) annotation is typed on the command line, and shown in ``--help``.
_PARSERS: dict[str, tuple[Callable[[str], Any], str]] = {
    "int": (int, "N"),
    "float": (float, "X"),
    "tuple[int, ...]": (parse_sizes, "SIZES"),
    "float | None": (_optional_float, "X|none"),
}


def _shown(value: Any) -> str:
    if isinstance(value, tuple):
        return ",".join(str(v) for v in value)
    return "none" if value is None else str(value)


def add_field_flags(parser: argparse._ActionsContainer, cls: type, prefix: str,
                    exclude: Collection[str] = ()) -> dict[str, str]:
    """One ``--flag`` per field of the dataclass ``cls``, its help from ``metadata["help"]`` (and, where
    the field has them, its parser from ``metadata["parse"]`` and its metavar from ``metadata["metavar"]``).

    The flags default to "not given" (:data:`argparse.SUPPRESS`), so that only what was typed
    reaches ``vars(args)``, under ``prefix + field name``; a ``bool`` field gets ``--name`` and
    ``--no-name``.

    :param parser: where the flags go (a parser or an argument group).
    :param cls: the dataclass.
    :param prefix: prepended to each field's name to make its ``dest``.
    :param exclude: fields with no flag (another flag sets them).
    :returns: ``{field name: flag}``.
    """
    flags: dict[str, str] = {}
    for f in dataclass_fields(cls):
        if f.name in exclude:
            continue
        flag = f"--{f.name.replace('_', '-')}"
        default = field_default(f)
        text = f"{f.metadata.get('help', f.name)} (default: {_shown(default)})"
        kwargs: dict[str, Any] = {"dest": prefix + f.name, "default": argparse.SUPPRESS, "help": text}
        if f.type == "bool" or isinstance(default, bool):
            kwargs["action"] = argparse.BooleanOptionalAction
        else:
            parse, metavar = _PARSERS.get(str(f.type), (type(default), None))
            # a field may name its own parser (a number or a word, say) and metavar
            kwargs["type"] = argparse_type(f.metadata.get("parse", parse))
            kwargs["metavar"] = f.metadata.get("metavar", metavar)
        parser.add_argument(flag, **kwargs)
        flags[f.name] = flag
    return flags


def given_fields(args: dict[str, Any], prefix: str) -> dict[str, Any]:
    """Pop the values :func:`add_field_flags` parsed under ``prefix`` out of ``args``; keyed by field name.

    :param args: ``vars(namespace)``, changed in place.
    :param prefix: as given to :func:`add_field_flags`.
    """
    return {key[len(prefix):]: args.pop(key) for key in [k for k in args if k.startswith(prefix)]}
