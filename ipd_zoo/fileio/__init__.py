"""The project's file I/O, for every file it writes (the population store, run directories,
reports, figures): crash-safe writes (:mod:`.atomic`) and one JSON rule (:mod:`.jsonio`).

The lowest floor of the package: it imports nothing of ipd_zoo.
"""

from .atomic import TMP_PREFIX, atomic_write_bytes, fsync_dir
from .jsonio import dumps, to_jsonable

__all__ = ["TMP_PREFIX", "atomic_write_bytes", "fsync_dir", "dumps", "to_jsonable"]
