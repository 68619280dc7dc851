"""Bring a population store up to the current format: ``python -m ipd_zoo.store.migrate PATH...``.

Format 1 -> 2: each ``member.json`` gains ``"version": 2``, ``weights_sha256`` and a ``sha256``
that covers the architecture as well as the weights. The migration verifies each member the
way format 1 could (the weights' digest, and that they rebuild the recorded architecture),
rewrites its ``member.json`` atomically, and writes the manifest last, so an interrupted
migration leaves a format-1 store that the same command finishes. A store already in the
current format is left as it is. It takes the store's lock, like any writer.

The new checksum certifies the architecture *as it is now*: migrate stores you trust.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from .errors import PopulationError, PopulationLockedError
from .lock import LockedError, SharedDirectoryLock
from .members import MEMBER_JSON, MEMBER_VERSION, member_record, read_member
from .population import (
    MANIFEST,
    MEMBERS_DIR,
    MIGRATABLE_VERSIONS,
    VERSION,
    _check_members_dir,
    _dumps,
    _missing,
    _remove_leftovers,
    _write,
    read_manifest,
)

__all__ = ["migrate", "main"]


def migrate(path: str | Path) -> int | None:
    """Migrate the store at ``path`` to the current format, in place.

    :param path: the store's directory.
    :returns: how many members were rewritten, or None when the store was already current.
    :raises MissingPopulationError: no store at ``path``.
    :raises PopulationLockedError: another process writes the store.
    :raises PopulationError: a member fails its (old-format) verification; nothing of the
        manifest is changed then.
    """
    store = Path(path)
    if not (store / MANIFEST).exists():
        raise _missing(store)
    try:
        lock = SharedDirectoryLock.join(store, what="population store")
    except LockedError as exc:
        raise PopulationLockedError(str(exc), store, exc.holder) from None
    try:
        with lock.mutex:
            _check_members_dir(store)
            _remove_leftovers(store)
            manifest = read_manifest(store, versions=(*MIGRATABLE_VERSIONS, VERSION))
            rewritten = 0
            for entry in manifest["members"]:
                folder = store / MEMBERS_DIR / entry["name"]
                policy, record, weights = read_member(folder, entry, store, old_format=True)
                if record.get("version") == MEMBER_VERSION:
                    continue  # done by an interrupted run of this command
                new = member_record(entry["name"], entry["index"], policy, record["metadata"], weights)
                _write(folder / MEMBER_JSON, _dumps(new, f"member {entry['name']!r}: {MEMBER_JSON}"))
                rewritten += 1
            if manifest["version"] == VERSION:  # a current store (perhaps with an old member copied in)
                return rewritten or None
            manifest["version"] = VERSION  # the commit point, as for every change of the store
            _write(store / MANIFEST, _dumps(manifest, MANIFEST))
            return rewritten
    finally:
        lock.leave()


def main(argv: Sequence[str] | None = None) -> int:
    """The command line: migrate each store given; exit 2 with one line on stderr on the first failure.

    :param argv: the arguments (default: ``sys.argv[1:]``).
    """
    parser = argparse.ArgumentParser(
        prog="python -m ipd_zoo.store.migrate",
        description="Bring population stores up to the current format (in place; safe to rerun).",
    )
    parser.add_argument("paths", nargs="+", metavar="PATH", help="a population store directory")
    args = parser.parse_args(argv)
    for path in args.paths:
        try:
            count = migrate(path)
        except (PopulationError, OSError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        if count is None:
            print(f"{path}: already format version {VERSION}, nothing to do")
        else:
            print(f"{path}: migrated to format version {VERSION} ({count} member(s) rewritten)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
