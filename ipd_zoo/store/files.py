"""Reading the store's files safely: regular files only, never through a link, with a size bound.

A ``weights.npz`` linked to ``/dev/zero`` would be read forever, a ``member.json`` that is a
FIFO would block ``open`` forever. Every file the store reads goes through
:func:`read_regular_file`, which opens without following a final symlink and without blocking,
checks on the open descriptor that it is a regular file, and refuses one over its bound.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

__all__ = ["MAX_JSON_BYTES", "MAX_WEIGHTS_BYTES", "UnsafeFileError", "read_regular_file", "entry_problem"]

#: Largest ``manifest.json`` or ``member.json`` the store reads (or writes).
MAX_JSON_BYTES = 16 << 20
#: Largest ``weights.npz`` the store reads (or writes), and the most its arrays may unpack to.
MAX_WEIGHTS_BYTES = 256 << 20


class UnsafeFileError(ValueError):
    """A file the store will not read; the message says why, without the path (the caller adds it)."""


def read_regular_file(path: Path, max_bytes: int) -> bytes:
    """The bytes of ``path``, a regular file of at most ``max_bytes``.

    :param path: the file.
    :param max_bytes: the size bound.
    :raises FileNotFoundError: there is no such file.
    :raises UnsafeFileError: it is a symbolic link, not a regular file, or too large.
    :raises OSError: it cannot be read.
    """
    try:
        # O_NONBLOCK: opening a FIFO would otherwise wait for a writer forever.
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UnsafeFileError("is a symbolic link (the store follows no links)") from None
        raise
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise UnsafeFileError(f"is not a regular file (it is a {_kind(info.st_mode)})")
        if info.st_size > max_bytes:
            raise UnsafeFileError(f"is {info.st_size} bytes, more than the store's limit of {max_bytes}")
        chunks, size = [], 0
        while True:  # the size may change while reading: read one byte past the bound at most
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
            if size > max_bytes:
                raise UnsafeFileError(f"grew past the store's limit of {max_bytes} bytes while being read")
        return b"".join(chunks)
    finally:
        os.close(fd)


def entry_problem(path: Path, kind: str = "directory") -> str | None:
    """Why ``path`` is not a real directory of the store (None when it is one, or is missing).

    :param path: a folder inside the store (``members/``, ``members/<name>``).
    :param kind: what it should be, for the message.
    """
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    if stat.S_ISLNK(mode):
        return f"is a symbolic link; a population store keeps its {kind} inside its own directory"
    if not stat.S_ISDIR(mode):
        return f"is a {_kind(mode)}, not a directory"
    return None


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "FIFO"), (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
                       (stat.S_ISSOCK, "socket"), (stat.S_ISDIR, "directory"), (stat.S_ISLNK, "symbolic link")):
        if test(mode):
            return name
    return "special file"
