"""Command line of ``train_population`` (also installed as ``ipd-train-population``).

Every flag is a field of :class:`~agents.training.config.PopulationConfig`; its help, choices
and parsing come from the field (the constraint's from :class:`~ipd_zoo.core.constraint.ConstraintSpec`),
so each is documented once.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import Field, fields
from typing import Any, Sequence

from ipd_zoo.store.population import PopulationError

from .reporting.summary import summary_table
from .training.config import PopulationConfig
from .arguments import argparse_type, field_default, json_object
from .training.run import PopulationRun

__all__ = ["build_parser", "main"]

PROG = "train_population"
INTERRUPTED = "interrupted — rerun the same command to resume"


def _add_flag(parser: argparse.ArgumentParser, f: Field) -> None:
    """``--name`` for the config field ``f``, its help ending with the default as one would type it."""
    meta, default = f.metadata, field_default(f)
    parse = meta.get("parse") or (json_object if isinstance(default, dict) else type(default))
    shown = meta.get("show", default)
    kwargs: dict[str, Any] = {"dest": f.name, "default": default, "help": f"{meta['help']} (default: {shown})"}
    if default is not None or "parse" in meta:
        kwargs["type"] = argparse_type(parse) if "parse" in meta or parse is json_object else parse
    if "choices" in meta:
        kwargs["choices"] = meta["choices"]
    if "metavar" in meta:
        kwargs["metavar"] = meta["metavar"]
    names = [f"--{f.name.replace('_', '-')}", *meta.get("aliases", ())]
    parser.add_argument(*names, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    """The parser; one flag per :class:`PopulationConfig` field (``--no-progress`` for ``progress``)."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=(
            "Train a population of policies on one task, one member after another. With --method ipd "
            "each member trains against all earlier ones and its episodes end when it acts too much "
            "like them (Interior Policy Differentiation). Resumable: rerun the same command after a "
            "crash or Ctrl-C."
        ),
    )
    for f in fields(PopulationConfig):
        if f.name == "progress":
            parser.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
        else:
            _add_flag(parser, f)
    return parser


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; returns the exit status (2 for bad settings, 130 when interrupted).

    :param argv: the arguments (default: ``sys.argv[1:]``).
    """
    config = PopulationConfig(**vars(build_parser().parse_args(argv)))
    try:
        try:
            run = PopulationRun(config)  # checks every setting before writing anything
        except (ValueError, TypeError, OSError, PopulationError) as exc:
            print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
            return 2
        summary = run.run()
    except KeyboardInterrupt:
        print(f"\n{INTERRUPTED}", file=sys.stderr)
        return 130
    print()
    print(summary_table(summary))
    print(f"\nwritten: {config.out}/summary.json, {config.out}/metrics.csv, {config.out}/population/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
