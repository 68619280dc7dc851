"""Command line of ``train_population`` (also installed as ``ipd-train-population``).

Every flag is a field of :class:`~agents.training.config.PopulationConfig`; its help, choices
and parsing come from the field (the constraint's from :class:`~ipd_zoo.core.constraint.ConstraintSpec`),
so each is documented once.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
from contextlib import contextmanager
from dataclasses import Field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator, Sequence

from ipd_zoo.store.population import MissingPopulationError, PopulationError

from ..learn.settings import field_default
from .arguments import add_field_flags, argparse_type, given_fields, json_object
from ..methods import METHODS
from ..learn.ppo_config import PPOConfig
from .extras import require
from ..runs.locks import LockedError
from ..training.config import RUN_PPO_FLAGS, PopulationConfig

if TYPE_CHECKING:
    from ..training.run import PopulationRun

__all__ = ["build_parser", "main"]

PROG = "train_population"
#: Exit status after Ctrl-C (128 + SIGINT) and after SIGTERM (128 + SIGTERM).
EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143
#: ``dest`` prefixes of the flags built from PPOConfig's fields and from the methods' settings.
_PPO, _METHOD = "ppo:", "method:"


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the run is, so it stops as on Ctrl-C (keeping its last iteration)."""


def _add_flag(parser: argparse.ArgumentParser, f: Field) -> None:
    """``--name`` for the config field ``f``, its help ending with the default as one would type it."""
    meta, default = f.metadata, field_default(f)
    parse = meta.get("parse") or (json_object if isinstance(default, dict) else type(default))
    shown = meta.get("show", default)
    kwargs: dict[str, Any] = {"dest": f.name, "default": default, "help": f"{meta['help']} (default: {shown})"}
    if isinstance(default, bool):  # --name / --no-name
        kwargs["action"] = argparse.BooleanOptionalAction
    elif default is not None or "parse" in meta:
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
            "crash, Ctrl-C or SIGTERM (which keep the last finished iteration), also after moving --out, "
            "or with a larger --members to add members to a finished population. One run per --out "
            "at a time."
        ),
    )
    for f in fields(PopulationConfig):
        if f.metadata.get("flag", True) is False:
            continue
        if f.name == "progress":
            parser.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
        else:
            _add_flag(parser, f)
    ppo = parser.add_argument_group(
        "PPO settings", "each a field of PPOConfig; --ppo JSON may set the same ones (not both, and not "
        f"{', '.join(RUN_PPO_FLAGS)}, which are {', '.join(RUN_PPO_FLAGS.values())})")
    add_field_flags(ppo, PPOConfig, _PPO, exclude=RUN_PPO_FLAGS)
    for method in METHODS.values():
        if method.settings is not None:
            group = parser.add_argument_group(f"--method {method.name} settings")
            add_field_flags(group, method.settings, f"{_METHOD}{method.name}:")
    return parser


def config_from_args(args: dict[str, Any]) -> PopulationConfig:
    """The run's settings from the parsed flags: the PPO flags merged into ``ppo``, the method's
    into ``method_settings``; a ``ValueError`` names a setting given twice or for another method.

    :param args: ``vars()`` of :func:`build_parser`'s result (changed in place).
    """
    given = given_fields(args, _PPO)
    twice = sorted(set(given) & set(args["ppo"]))
    if twice:
        key = twice[0]
        raise ValueError(f"--ppo sets {key} and so does --{key.replace('_', '-')}: give it once")
    args["ppo"] = {**args["ppo"], **given}
    settings: dict[str, Any] = {}
    for key, value in given_fields(args, _METHOD).items():
        method, name = key.split(":", 1)
        if method != args["method"]:
            raise ValueError(f"--{name.replace('_', '-')} is a setting of --method {method}, not {args['method']}")
        settings[name] = value
    return PopulationConfig(**args, method_settings=settings)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _start_error(exc: BaseException, config: PopulationConfig) -> str:
    """The one-line error of a refused start, in the command line's terms."""
    if isinstance(exc, MissingPopulationError) and config.peers_from:
        return (f"--peers-from {config.peers_from}: no population store there (no manifest.json); "
                "point it at a run's population/ folder, or run without --peers-from")
    if isinstance(exc, MissingPopulationError):
        return f"{_one_line(exc).split('; pass create=True')[0]}; check --out {config.out}"
    return _one_line(exc)


def _resume_command(argv: Sequence[str] | None) -> str:
    """The command that resumes this run, as the user would type it."""
    args = list(sys.argv[1:] if argv is None else argv)
    script = sys.argv[0] if sys.argv and Path(sys.argv[0]).name == "train_population.py" else None
    prog = ["python", script] if script else ["ipd-train-population"]
    return shlex.join([*prog, *args])


@contextmanager
def _sigterm_interrupts() -> Iterator[None]:
    """While training, SIGTERM raises :class:`Terminated` (the default would kill the run outright)."""

    def terminate(signum: int, frame: Any) -> None:
        raise Terminated

    try:
        previous = signal.signal(signal.SIGTERM, terminate)
    except ValueError:  # not the main thread: leave SIGTERM alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command; returns the exit status (2 bad settings or a busy --out, 1 a failed write
    such as a full disk, 130 on Ctrl-C, 143 on SIGTERM).

    :param argv: the arguments (default: ``sys.argv[1:]``).
    """
    try:
        config = config_from_args(vars(build_parser().parse_args(argv)))
    except ValueError as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    require(PROG, "train")  # after parsing, so --help answers without the extra
    from ..evaluation.summary import summary_table
    from ..training.run import PopulationRun  # torch: only once the flags are parsed and the extra is there

    run: PopulationRun | None = None
    with _sigterm_interrupts():
        try:
            try:
                run = PopulationRun(config)  # checks every setting, then locks --out, before writing anything
            except (ValueError, TypeError, OSError, PopulationError, LockedError) as exc:
                print(f"{PROG}: error: {_start_error(exc, config)}", file=sys.stderr)
                return 2
            summary = run.run()
        except KeyboardInterrupt as exc:
            kept = run.kept() if run is not None else "nothing: training had not started"
            print(f"\n{PROG}: {'terminated' if isinstance(exc, Terminated) else 'interrupted'}; kept {kept}",
                  file=sys.stderr)
            print(f"resume with: {_resume_command(argv)}", file=sys.stderr)
            return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED
        except OSError as exc:  # a full disk, for one: every file is written atomically, the last checkpoint holds
            print(f"{PROG}: error: {_one_line(exc)}; the last checkpoint is kept: fix this and rerun the same "
                  "command to resume", file=sys.stderr)
            return 1
    print()
    print(summary_table(summary))
    print(f"\nwritten: {config.out}/summary.json, {config.out}/metrics.csv, {config.out}/population/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
