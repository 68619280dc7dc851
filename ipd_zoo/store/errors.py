"""The population store's exceptions: every one a :class:`PopulationError` with a one-line message.

Subclasses carry what a command line needs to phrase its own message (the store's path, the
lock's holder, the migration command) without parsing the text.
"""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

from .lock import LockedError

__all__ = [
    "PopulationError",
    "MissingPopulationError",
    "PopulationLockedError",
    "PopulationWriteError",
    "OldFormatError",
    "migrate_command",
]


class PopulationError(ValueError):
    """A corrupt or mismatched store or member; the message names the member/file and the problem."""


class MissingPopulationError(PopulationError, FileNotFoundError):
    """No store at the path that was opened for reading (also a ``FileNotFoundError``).

    :param message: the one-line explanation.
    :param path: the path that was opened.
    :param damaged: ``manifest.json`` is missing but ``members/`` holds members (not a typo).
    :param suggestion: a store nearby that was probably meant (``path/population``), or None.
    """

    def __init__(self, message: str, path: Path, damaged: bool = False, suggestion: Path | None = None):
        super().__init__(message)
        self.path = path
        self.damaged = damaged
        self.suggestion = suggestion


class PopulationLockedError(PopulationError, LockedError):
    """Another process is writing the store (one writer per store).

    ``directory`` is the store, ``holder`` what its lock file says (``pid``, ``host``).
    """

    def __init__(self, message: str, directory: Path, holder: dict[str, Any]):
        PopulationError.__init__(self, message)
        self.directory = directory
        self.holder = dict(holder)


class PopulationWriteError(PopulationError, OSError):
    """A write to the store failed; the message names the operation and the file.

    ``errno`` is that of the failure (e.g. ``errno.ENOSPC``), ``path`` the file. (Not
    ``filename``: an ``OSError`` with one prints ``[Errno ...]`` instead of the message.)
    """

    def __init__(self, message: str, errno: int | None = None, path: Path | None = None):
        PopulationError.__init__(self, message)
        self.errno = errno
        self.path = path


class OldFormatError(PopulationError):
    """The store (or a member) is in an older format; :attr:`command` migrates it.

    :param message: the one-line explanation, ending with the command.
    :param path: the store.
    :param version: the format version found.
    """

    def __init__(self, message: str, path: Path, version: Any):
        super().__init__(message)
        self.path = path
        self.version = version
        self.command = migrate_command(path)


def migrate_command(path: Path | str) -> str:
    """The shell command that migrates the store at ``path`` to the current format.

    :param path: the store.
    """
    return f"python -m ipd_zoo.store.migrate {shlex.quote(str(path))}"
