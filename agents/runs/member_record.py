"""What a member's metadata records of its training, read back one way everywhere: the peers
it trained against (``trained_against``, written at freeze) and the constraint it trained under
(``constraint_spec``). The report, ``ipd-watch`` and anything else that measures a member
against "its" peers use these.

Each entry names one peer: ``{"name": ..., "store": ..., "weights_sha256": ...}``, the store's
path as the run was given it (``--peers-from`` for seeded peers, the run's own
``population/`` for the earlier members). Reading back, a peer is looked up first in the
member's own store (by name and weights hash, so a run directory that was moved still
resolves), then at the recorded path; a peer whose weights changed since is an error, never
silently another policy.

A store copied into the repository by ``scripts/archive_grid.py`` keeps the paths its run was
given, which a fresh clone does not have. When the recorded path cannot be read and the member's
own store lies inside such an archive (a folder with an ``ARCHIVE`` file), the peer is looked up,
by name and weights hash, among the stores under the folder that holds the archive (the archives
beside it) and, failing that, under the folder above it (for a cell of a collection such as
``benchmarks/data/repro/hopper-state-budget/``, the other archives of ``benchmarks/data/repro``; never
a filesystem root or the home folder). Candidates are found from the members' ``member.json`` files
alone, and only a match is opened and verified. Copies that share the weights but differ in
architecture or state sample are refused as ambiguous, never one of them silently.

Members frozen before the record existed have no entry: :func:`recorded_peers` returns
``None`` and the caller falls back to deriving the peers (and says so).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Callable, Sequence

from ipd_zoo import ConstraintSpec

from ipd_zoo.peers import FrozenMLP
from ipd_zoo.store.population import Member, Population, PopulationError

__all__ = ["TRAINED_AGAINST", "PeerRecordError", "peer_entries", "recorded_peers", "recorded_constraint"]

#: The metadata key of the record.
TRAINED_AGAINST = "trained_against"
_FIELDS = ("name", "store", "weights_sha256")
#: The settings of a recorded constraint that a re-measurement reuses: r0 is chosen apart (a flag,
#: the store's threshold) and a re-measurement never ends an episode.
_REUSED = tuple(f.name for f in dataclasses.fields(ConstraintSpec) if f.name not in ("threshold", "enforce"))


class PeerRecordError(ValueError):
    """A member's ``trained_against`` record is malformed or names a peer that cannot be found."""


def peer_entries(store: Population, names: Sequence[str], given_path: str | Path) -> list[dict[str, str]]:
    """The record of the peers ``names`` of ``store``, in order.

    :param store: the store that holds them.
    :param names: the peers' member names.
    :param given_path: the store's path as the run was given it (recorded verbatim).
    """
    return [{"name": name, "store": str(given_path), "weights_sha256": store.weights_sha256(name)} for name in names]


def recorded_peers(member: Member, store: Population) -> list[FrozenMLP] | None:
    """The policies ``member`` trained against, from its record; ``None`` for a member without one.

    :param member: a member of ``store``.
    :param store: the member's own store.
    :raises PeerRecordError: the record is malformed, or a peer is missing or has changed.
    """
    entries = member.metadata.get(TRAINED_AGAINST)
    if entries is None:
        return None
    if not isinstance(entries, list) or not all(_well_formed(e) for e in entries):
        raise PeerRecordError(f"{member.name} in {store.path}: {TRAINED_AGAINST} must be a list of "
                              f"{{{', '.join(_FIELDS)}}} entries, got {entries!r:.200}")
    opened: dict[str, Population | None] = {}  # None: a recorded path this machine does not have
    root = _archive_root(store.path)
    indexes: dict[Path, _Index] = {}  # each folder searched, read on first need

    def index(folder: Path) -> _Index:
        if folder not in indexes:
            indexes[folder] = _index_under(folder)
        return indexes[folder]

    return [_peer(member, entry, store, opened, root, index) for entry in entries]


def recorded_constraint(member: Member) -> dict[str, Any]:
    """The constraint settings the member trained under (rule, tS, b, votes, metric), as
    :class:`~ipd_zoo.ConstraintSpec` keywords; ``{}`` where none is recorded.

    :param member: a member of a store.
    """
    recorded = member.metadata.get("constraint_spec")
    if not isinstance(recorded, dict):
        return {}
    return {key: recorded[key] for key in _REUSED if key in recorded}


def _well_formed(entry: Any) -> bool:
    return isinstance(entry, dict) and all(isinstance(entry.get(key), str) for key in _FIELDS)


def _peer(member: Member, entry: dict, own: Population, opened: dict[str, Population | None],
          root: Path | None, index: Callable[[Path], _Index]) -> FrozenMLP:
    name, digest = entry["name"], entry["weights_sha256"]
    if name in own and own.weights_sha256(name) == digest:
        return own[name].policy
    where = f"{member.name} in {own.path} trained against {name} of {entry['store']}"
    if entry["store"] not in opened:
        try:
            opened[entry["store"]] = Population(entry["store"])
        except (PopulationError, OSError) as exc:
            if root is None:
                raise PeerRecordError(f"{where}, which cannot be read: {exc}") from None
            opened[entry["store"]] = None  # a path of the machine the archived run trained on
    source = opened[entry["store"]]
    if source is None:
        return _archived_peer(name, digest, where, root, index)
    if name not in source:
        raise PeerRecordError(f"{where}, which that store no longer holds")
    if source.weights_sha256(name) != digest:
        raise PeerRecordError(f"{where}, whose weights have changed since (sha256 {digest[:12]}... recorded)")
    return source[name].policy


#: The marker file ``scripts/archive_grid.py`` leaves in an archive's root folder.
ARCHIVE_MARKER = "ARCHIVE"


def _archive_root(path: Path | str) -> Path | None:
    """The archive folder ``path`` lies in (the nearest one above it with an ``ARCHIVE`` file), or ``None``."""
    here = Path(path).resolve()
    for folder in (here, *here.parents):
        if (folder / ARCHIVE_MARKER).is_file():
            return folder
    return None


#: ``(member name, weights sha256) -> [(store path, (architecture, states sha256))]`` of a folder's stores.
_Index = dict[tuple[str, str], list[tuple[Path, tuple[str, Any]]]]


def _search_folders(root: Path) -> tuple[Path, ...]:
    """Where the peers of the archive ``root`` are looked for, nearest first: the folder that holds it
    (the archives beside it), then the folder above that (their collection), unless that is a
    filesystem root or the home folder, whose every file a search would read."""
    near, far = root.parent, root.parent.parent
    if far == near or far == Path(far.anchor) or far == Path.home():
        return (near,)
    return near, far


def _index_under(folder: Path) -> _Index:
    """Every member under ``folder``, by name and weights hash, read off its ``member.json`` alone (a
    store is opened only once it matches; an unreadable record is no candidate)."""
    found: _Index = {}
    for record_file in sorted(folder.rglob("population/members/*/member.json")):
        try:
            record = json.loads(record_file.read_text())
            key = (record["name"], record["weights_sha256"])
            form = (json.dumps(record.get("architecture"), sort_keys=True), record.get("states_sha256"))
        except (OSError, ValueError, KeyError, TypeError):
            continue
        found.setdefault(key, []).append((record_file.parents[2], form))
    return found


def _archived_peer(name: str, digest: str, where: str, root: Path, index: Callable[[Path], _Index]) -> FrozenMLP:
    """Peer ``name`` with weights ``digest`` from the stores near the archive ``root``, the nearest
    folder's first (the next folder is read only if the nearer one has no match)."""
    folders = _search_folders(root)
    for folder in folders:
        found = index(folder).get((name, digest), [])
        if len({form for _, form in found}) > 1:
            raise PeerRecordError(f"{where}: that path is not on this machine, and the stores under {folder} hold "
                                  f"{name} with those weights in different forms (architecture or state sample): "
                                  + ", ".join(str(path) for path, _ in found))
        for path, _ in found:
            try:
                store = Population(path)
            except (PopulationError, OSError):
                continue
            if name in store and store.weights_sha256(name) == digest:
                return store[name].policy
    raise PeerRecordError(f"{where}: that path is not on this machine, and no store under "
                          f"{' or '.join(str(f) for f in folders)} holds {name} with those weights "
                          f"(sha256 {digest[:12]}...)")
