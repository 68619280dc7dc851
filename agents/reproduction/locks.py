"""One writer per directory: an exclusive ``flock`` on a ``.lock`` file inside it.

The kernel drops a ``flock`` when its holder dies, however it dies (kill -9 included), so a
lock never outlives its writer and a retried task can always take it. The lock file holds
who took it (host, pid, and the pid of the driver that started it): a lock held by a worker
whose driver on this host is already dead belongs to a run being torn down, and is waited
for a little instead of refused.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from pathlib import Path
from typing import Any

__all__ = ["DirectoryLock", "LockedError", "LOCK_FILE", "ORPHAN_WAIT_S"]

LOCK_FILE = ".lock"
#: How long to wait for a lock held by the worker of a dead driver (Ray takes seconds to end it).
ORPHAN_WAIT_S = 60.0


class LockedError(RuntimeError):
    """Another live process holds the directory's lock."""


class DirectoryLock:
    """An exclusive, non-blocking lock on ``directory/.lock``; a context manager.

    :param directory: the directory to guard (created if missing).
    :param driver_pid: the pid of the driver this writer works for (recorded in the lock file).
    :param what: how the error names the directory, e.g. ``"population"``.
    """

    def __init__(self, directory: Path | str, driver_pid: int | None = None, what: str = "directory"):
        self.directory = Path(directory)
        self.path = self.directory / LOCK_FILE
        self.driver_pid = driver_pid
        self.what = what
        self._fd: int | None = None

    def acquire(self, orphan_wait_s: float = ORPHAN_WAIT_S) -> "DirectoryLock":
        """Take the lock or raise :class:`LockedError` naming the directory and its holder.

        :param orphan_wait_s: how long to wait when the holder's driver is dead.
        """
        self.directory.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        deadline = time.monotonic() + orphan_wait_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                holder = read_holder(self.path)
                if not _orphaned(holder) or time.monotonic() > deadline:
                    os.close(fd)
                    raise LockedError(
                        f"{self.what} {self.directory} is being written by another process "
                        f"({_describe(holder)}); wait for it to finish or stop it"
                    ) from None
                time.sleep(0.5)
        # Written in place, not replaced: the lock belongs to this inode.
        record = {"host": socket.gethostname(), "pid": os.getpid(), "driver_pid": self.driver_pid,
                  "since": time.time()}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(record).encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        """Drop the lock (the file stays: removing it would race with a waiting writer)."""
        if self._fd is not None:
            os.close(self._fd)  # closing the only descriptor releases the flock
            self._fd = None

    def __enter__(self) -> "DirectoryLock":
        return self if self._fd is not None else self.acquire()  # ``with lock.acquire(...)`` too

    def __exit__(self, *exc: Any) -> None:
        self.release()


def read_holder(path: Path) -> dict[str, Any]:
    """What the lock file says about its holder (empty if unreadable or not yet written).

    :param path: the ``.lock`` file.
    """
    try:
        return json.loads(path.read_text() or "{}")
    except (OSError, ValueError):
        return {}


def _orphaned(holder: dict[str, Any]) -> bool:
    """The holder works for a driver on this host that is gone: Ray is about to end it."""
    pid = holder.get("driver_pid")
    if holder.get("host") != socket.gethostname() or not isinstance(pid, int) or pid == holder.get("pid"):
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


def _describe(holder: dict[str, Any]) -> str:
    if not holder:
        return "holder unknown"
    return f"pid {holder.get('pid')} on {holder.get('host')}"
