"""One writer per directory: an exclusive ``flock`` on a ``.lock`` file inside it.

The kernel drops a ``flock`` when its holder dies, however it dies (kill -9 included), so a
lock never outlives its writer and a retried task can always take it. The lock file holds
who took it (host, pid, and the pid of the driver that started it): a lock held by a worker
whose driver on this host is already dead belongs to a run being torn down, and is waited
for a little instead of refused.

:class:`DirectoryLock` is one lock on one descriptor. :class:`SharedDirectoryLock` is the
same lock shared by everything in one process that writes the directory (the population
store opens one object per caller): the first user takes it, the last one to let go drops it.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import stat
import threading
import time
from pathlib import Path
from typing import Any

__all__ = ["DirectoryLock", "LockedError", "SharedDirectoryLock", "LOCK_FILE", "ORPHAN_WAIT_S", "read_holder"]

LOCK_FILE = ".lock"
#: How long to wait for a lock held by the worker of a dead driver (Ray takes seconds to end it).
ORPHAN_WAIT_S = 60.0
#: How long a refusal waits for a new holder to write its record (to name it).
_RECORD_WAIT_S = 1.0
#: A holder record is a line of JSON; more than this is not one.
_HOLDER_MAX_BYTES = 4096


class LockedError(RuntimeError):
    """Another live process holds the directory's lock.

    :param message: the one-line explanation.
    :param directory: the locked directory.
    :param holder: what the lock file says about its holder (``host``, ``pid``, ...; may be empty).
    """

    def __init__(self, message: str, directory: Path | None = None, holder: dict[str, Any] | None = None):
        super().__init__(message)
        self.directory = directory
        self.holder = dict(holder or {})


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

    @property
    def held(self) -> bool:
        """Whether this object holds the lock."""
        return self._fd is not None

    def acquire(self, orphan_wait_s: float = ORPHAN_WAIT_S) -> "DirectoryLock":
        """Take the lock or raise :class:`LockedError` naming the directory and its holder.

        :param orphan_wait_s: how long to wait when the holder's driver is dead.
        :raises LockedError: another live process holds it.
        :raises OSError: the lock file cannot be opened, or is not a regular file (the
            message names it).
        """
        self.directory.mkdir(parents=True, exist_ok=True)
        fd = _open_lock_file(self.path)
        start = time.monotonic()
        deadline = start + orphan_wait_s
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                holder = read_holder(self.path)
                if not holder and time.monotonic() < start + _RECORD_WAIT_S:
                    time.sleep(0.02)  # the holder has just taken it and is writing its record
                    continue
                if not _orphaned(holder) or time.monotonic() > deadline:
                    os.close(fd)
                    raise LockedError(
                        f"{self.what} {self.directory} is being written by another process "
                        f"({_describe(holder)}); wait for it to finish or stop it",
                        self.directory,
                        holder,
                    ) from None
                time.sleep(0.5)
        # Written in place, not replaced: the lock belongs to this inode.
        record = {"host": socket.gethostname(), "pid": os.getpid(), "driver_pid": self.driver_pid,
                  "since": time.time()}
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(record).encode(), 0)
        except OSError as exc:
            os.close(fd)
            raise OSError(exc.errno, f"cannot record the holder in {self.path}: {exc.strerror}") from exc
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


class SharedDirectoryLock:
    """The lock of one directory, shared by the users of one process and counted.

    ``flock`` belongs to an open file, so two objects of one process that each opened the
    lock file would refuse each other. Users of a directory therefore share one
    :class:`DirectoryLock` through :meth:`join`/:meth:`leave`; the first ``join`` takes it, the
    last ``leave`` drops it. :attr:`mutex` serialises the users' writes within the process.
    A forked child does not inherit the holding: its first ``join`` takes the lock afresh
    (and is refused while the parent holds it).
    """

    _registry: dict[tuple[int, int], "SharedDirectoryLock"] = {}
    _registry_mutex = threading.Lock()

    def __init__(self, lock: DirectoryLock):
        self.lock = lock
        self.mutex = threading.RLock()
        self.users = 0
        self.pid = os.getpid()

    @classmethod
    def join(cls, directory: Path | str, what: str = "directory") -> "SharedDirectoryLock":
        """Count one more user of ``directory``'s lock, taking it if this process holds none.

        :param directory: an existing directory.
        :param what: how a refusal names the directory.
        :raises LockedError: another process holds the lock.
        """
        info = os.stat(directory)
        key = (info.st_dev, info.st_ino)  # the directory itself, however its path is spelled
        with cls._registry_mutex:
            shared = cls._registry.get(key)
            if shared is None or shared.pid != os.getpid():
                shared = cls(DirectoryLock(directory, what=what).acquire(orphan_wait_s=0))
                cls._registry[key] = shared
            shared.users += 1
            return shared

    def leave(self) -> None:
        """Count one user fewer; the last one drops the lock."""
        with self._registry_mutex:
            if self.pid != os.getpid():
                return  # a forked child's copy: the parent's lock is not the child's to drop
            self.users -= 1
            if self.users <= 0:
                self.lock.release()
                for key, shared in list(self._registry.items()):
                    if shared is self:
                        del self._registry[key]


def read_holder(path: Path) -> dict[str, Any]:
    """What the lock file says about its holder (empty if unreadable or not yet written).

    :param path: the ``.lock`` file.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError:
        return {}
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return {}
        data = json.loads(os.read(fd, _HOLDER_MAX_BYTES) or b"{}")
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}
    finally:
        os.close(fd)


def _open_lock_file(path: Path) -> int:
    """The lock file's descriptor: never through a symlink, never anything but a regular file."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o666)
    except OSError as exc:
        raise OSError(exc.errno, f"cannot open the lock file {path}: {exc.strerror}") from exc
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise OSError(f"the lock file {path} is not a regular file")
    return fd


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
