"""What the reporting commands share: one-line errors, Ctrl-C and write failures.

Every command (``ipd-watch``, ``ipd-report``, ``ipd-evaluate``, ``ipd-plot``, ``ipd-summarise``)
reports bad input as one line on stderr, ``PROG: error: ...``, with exit status 2. Inside
:func:`guarded`, Ctrl-C ends the command with one line and status 130 (files are written
atomically, so none is left half-written), and an ``OSError`` while writing (a full disk) or an
:class:`~agents.apps.outputs.OutputError` is one line with status 2.
"""

from __future__ import annotations

import argparse
import sys
from contextlib import contextmanager
from typing import Iterator, NoReturn

from .outputs import OutputError, describe_os_error

__all__ = ["INTERRUPTED_STATUS", "OneLineParser", "fail", "guarded"]

#: Exit status after Ctrl-C (128 + SIGINT), as shells report it.
INTERRUPTED_STATUS = 130


def fail(prog: str, message: str) -> NoReturn:
    """Print ``PROG: error: MESSAGE`` (first line only) on stderr and exit with status 2.

    :param prog: the command's name.
    :param message: what is wrong, naming the file, argument or member.
    """
    line = str(message).strip().splitlines()[0] if str(message).strip() else "failed"
    print(f"{prog}: error: {line}", file=sys.stderr)
    raise SystemExit(2)


class OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (the usage itself is in ``--help``)."""

    def error(self, message: str) -> NoReturn:
        fail(self.prog, message)


@contextmanager
def guarded(prog: str) -> Iterator[None]:
    """Run the command's work: Ctrl-C -> one line, exit 130; a write failure -> one line, exit 2.

    :param prog: the command's name, used in the messages.
    """
    try:
        yield
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted; finished outputs are kept, none is half-written", file=sys.stderr)
        raise SystemExit(INTERRUPTED_STATUS) from None
    except OutputError as exc:
        fail(prog, str(exc))
    except OSError as exc:
        fail(prog, describe_os_error(exc))
