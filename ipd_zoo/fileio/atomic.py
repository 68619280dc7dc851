"""Crash-safe file writes: a file is either its old content or its new content, never half."""

from __future__ import annotations

import os
import uuid
from pathlib import Path

__all__ = ["TMP_PREFIX", "atomic_write_bytes", "fsync_dir"]

#: Temporary files start with this; a reader that finds one knows a write was interrupted.
TMP_PREFIX = ".tmp-"


def atomic_write_bytes(path: Path | str, data: bytes) -> None:
    """Write via a temp file in the same directory + flush + fsync + ``os.replace``."""
    path = Path(path)
    tmp = path.parent / f"{TMP_PREFIX}{path.name}-{uuid.uuid4().hex[:12]}"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    fsync_dir(path.parent)


def fsync_dir(path: Path | str) -> None:
    """Make a rename in ``path`` durable (best effort: not every filesystem allows it)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
