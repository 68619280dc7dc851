"""Where a command's outputs go: checked before the long work, and write errors as one line.

:func:`check_output_file` and :func:`check_output_folder` look at an output location before
anything is computed, so a wrong ``--out`` fails in a second rather than after the rendering or
evaluation it would have stored. Writability is tried, not guessed from permission bits (root
passes every permission check, yet a read-only or pseudo filesystem still refuses): a
temporary file is made and removed in the nearest folder that exists. Nothing is created
there. :func:`describe_os_error` turns an ``OSError`` met while writing (a full disk) into
the line the command prints.
"""

from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path

from ipd_zoo.fileio.atomic import TMP_PREFIX

__all__ = ["OutputError", "check_output_file", "check_output_folder", "describe_os_error"]


class OutputError(ValueError):
    """An output location that cannot be written; the message names it and says why."""


def _nearest_existing(path: Path, what: str) -> Path:
    """The nearest folder at or above ``path`` that exists (a file on the way is an error)."""
    for parent in (path, *path.parents):
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{what} {path}: {parent} is a file, not a folder")
            return parent
    return Path(".").resolve()


def _try_writing(folder: Path, path: Path, what: str) -> None:
    try:
        fd, name = tempfile.mkstemp(prefix=f"{TMP_PREFIX}probe-", dir=folder)
    except OSError as exc:
        raise OutputError(f"{what} {path}: cannot write in {folder} ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(name)


def check_output_folder(path: Path | str, what: str = "output folder") -> Path:
    """Fail now unless ``path`` is (or can be made) a folder this process can write in.

    :param path: the folder the outputs go to; it need not exist (nothing is created).
    :param what: how the message names it, e.g. ``"--out"``.
    :returns: ``path`` as a :class:`~pathlib.Path`.
    :raises OutputError: ``path`` or a folder above it is a file, or it cannot be written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{what} {path} is a file, not a folder")
    _try_writing(_nearest_existing(path, what), path, what)
    return path


def check_output_file(path: Path | str, what: str = "output file", *, parent_must_exist: bool = False) -> Path:
    """Fail now unless a file can be written at ``path`` (replacing any file there).

    :param path: the file to write.
    :param what: how the message names it, e.g. ``"--json"``.
    :param parent_must_exist: the command does not create the file's folder.
    :returns: ``path`` as a :class:`~pathlib.Path`.
    :raises OutputError: ``path`` is a folder, its folder is missing (when it must exist) or
        is a file, or it cannot be written.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{what} {path} is a folder; give the file to write, e.g. {path / 'out'}")
    if parent_must_exist and not path.parent.is_dir():
        raise OutputError(f"{what} {path}: the folder {path.parent} does not exist")
    _try_writing(_nearest_existing(path.parent, what), path, what)
    return path


def describe_os_error(exc: OSError) -> str:
    """One line for an ``OSError`` met while writing outputs: the file and the reason."""
    reason = exc.strerror or str(exc)
    if exc.errno == errno.ENOSPC:
        reason = "no space left on the device"
    if exc.filename is None:
        return f"cannot write the outputs: {reason}"
    return f"cannot write {exc.filename}: {reason}"
