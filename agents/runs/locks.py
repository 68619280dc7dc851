"""One writer per population directory: the store's ``flock`` lock, used by the grid runner.

The lock lives in :mod:`ipd_zoo.store.lock` (the population store takes it too); this module
keeps the names the runner and its tests import.
"""

from __future__ import annotations

from ipd_zoo.store.lock import LOCK_FILE, ORPHAN_WAIT_S, DirectoryLock, LockedError, read_holder

__all__ = ["DirectoryLock", "LockedError", "LOCK_FILE", "ORPHAN_WAIT_S", "read_holder"]
