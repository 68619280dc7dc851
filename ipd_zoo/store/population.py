"""Population store: a directory of frozen policies, some of which are the peers of the next learner.

Interior Policy Differentiation trains policies one after another; each new learner must be
different from the policies before it. Finished policies are *frozen* into this store, and the
*promoted* ones form the peer set handed to the next learner (:meth:`Population.peers`).

Layout on disk::

    <path>/
        manifest.json           {"format": "ipd-zoo-population", "version": 2,
                                 "task": str | null, "obs_dim": int | null, "act_dim": int | null,
                                 "members": [{"name", "index", "promoted"}, ...]}
        .lock                   the writer's lock (see below)
        members/<name>/
            weights.npz         FrozenMLP.to_arrays()
            states.npz          optional: StateSample.to_arrays(), the states it visited
            member.json         {"version": 2, "name", "index", "architecture", "metadata",
                                 "weights_sha256", "sha256", ["states_sha256"]}

``architecture`` is :attr:`FrozenMLP.architecture` (layer sizes, activations, ``obs_clip``);
``weights_sha256`` is the digest of ``weights.npz`` and ``sha256`` the digest of the
architecture and the weights together (:func:`~ipd_zoo.store.members.member_checksum`), so
editing anything that changes what a member computes is detected. A store of format version 1
is refused with the command that migrates it (:mod:`ipd_zoo.store.migrate`).

One writer per store. A process writes a store only while it holds the store's lock, an
exclusive ``flock`` on ``<path>/.lock`` (the kernel drops it when the process dies). A
:class:`Population` takes it when opened with ``create=True`` or ``writer=True``, or else at its
first change (``freeze``, ``promote``, ``demote``, ``update_metadata``, or opening with a
``task``/dims the store does not record yet), and keeps it until :meth:`Population.close`
(or the end of a ``with`` block, or garbage collection). A second process is refused
with :class:`PopulationLockedError`, naming the store and the holder's pid and host: a trainer
holds its store from opening to the end, so a second trainer on the same store is refused at
once rather than losing members. Objects of one process share the lock, and every change
re-reads the store under it, so they do not lose each other's members. Readers take no lock
and write nothing: they may open the store, list it and load members beside a writer.

Commit protocol. Every file is written to a temporary file in its own directory, flushed,
``fsync``-ed and moved into place with ``os.replace``. A new member is built in a temporary
directory inside ``members/`` and renamed to ``members/<name>``; only then is it listed in the
manifest, which is written last. The manifest is the single source of truth: a crash at any
point leaves the previously committed members readable. Leftover temporary entries (names
starting with ``.tmp-``) are ignored by readers and removed by the writer holding the lock; a
member directory that the manifest does not list is ignored (and replaced if a member of that
name is frozen later). A failed write raises :class:`PopulationWriteError` (an ``OSError``)
naming the operation and the file.

Loading verifies everything: the manifest's structure, each member's ``member.json``, the
checksums and that the weights rebuild the recorded architecture. Any problem raises
:class:`PopulationError` naming the member and the file (or ``manifest.json``). The store reads
regular files only, never through a symbolic link (``members/`` and the member folders must be
real directories), and none larger than :data:`~ipd_zoo.store.files.MAX_JSON_BYTES` (JSON) or
:data:`~ipd_zoo.store.files.MAX_WEIGHTS_BYTES` (``weights.npz``).

Metadata is free-form JSON. numpy scalars and arrays are converted to Python numbers and lists,
tuples to lists and paths to strings. Non-finite floats (NaN, +-inf) are stored as ``null``
(JSON has no representation for them), so e.g. ``final_return=float("nan")`` reads back as ``None``.
Values of any other type raise :class:`PopulationError`. Reads are served from memory (open the
store again to see another process's changes).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import json
import os
import re
import shutil
import stat
import uuid
import weakref
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from ..peers.frozen import FrozenMLP
from ..fileio.atomic import TMP_PREFIX as _TMP
from ..fileio.atomic import atomic_write_bytes
from ..fileio.atomic import fsync_dir as _fsync_dir
from .errors import (
    MissingPopulationError,
    OldFormatError,
    PopulationError,
    PopulationLockedError,
    PopulationWriteError,
    migrate_command,
)
from .files import MAX_JSON_BYTES, MAX_WEIGHTS_BYTES, UnsafeFileError, entry_problem, read_regular_file
from ..fileio.jsonio import dumps, to_jsonable
from .lock import LOCK_FILE, LockedError, SharedDirectoryLock
from .members import MEMBER_JSON, WEIGHTS, member_record, npz_bytes, read_member
from .states_file import MAX_STATES_BYTES, STATES, states_bytes
from ..peers.states import StateSample, state_sample_of

__all__ = [
    "Population",
    "Member",
    "PopulationError",
    "MissingPopulationError",
    "PopulationLockedError",
    "PopulationWriteError",
    "OldFormatError",
]

FORMAT = "ipd-zoo-population"
VERSION = 2
#: Manifest versions the migration reads (:mod:`ipd_zoo.store.migrate`).
MIGRATABLE_VERSIONS = (1,)
MANIFEST = "manifest.json"
MEMBERS_DIR = "members"
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}\Z")


@dataclass(frozen=True)
class Member:
    """One frozen policy of a population.

    :param name: directory name under ``members/``, e.g. ``"member_000"``.
    :param index: position in the population (order of freezing).
    :param policy: the frozen policy.
    :param metadata: free-form JSON (task, method, threshold, seed, final_return, ...).
    :param promoted: whether the member is in the peer set.

    ``policy.states`` is the member's :class:`~ipd_zoo.peers.StateSample` (``None`` if it has none).
    """

    name: str
    index: int
    policy: FrozenMLP
    metadata: dict
    promoted: bool


class Population:
    """A directory store of frozen policies (see the module docstring for the layout and locking).

    :param path: the store's directory.
    :param task: task id; checked against the store, or fixes it when the store has none yet.
    :param obs_dim: observation size; checked against the store, or fixes it.
    :param act_dim: action size; checked against the store, or fixes it.
    :param create: create the store when ``path`` holds none. Off by default, so that a
        mistyped path is an error rather than a new, empty store. Opens as the writer.
    :param writer: take the store's lock now (a writer that is refused up front rather than at
        its first change); ``create=True`` implies it.
    :raises MissingPopulationError: ``create=False`` and there is no store at ``path``
        (a :class:`PopulationError` and a ``FileNotFoundError``).
    :raises PopulationLockedError: opened as the writer while another process writes the store.
    :raises OldFormatError: the store is in an older format (its ``command`` migrates it).
    :raises PopulationError: the store is corrupt, or its task/dims differ from the given ones.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        task: str | None = None,
        obs_dim: int | None = None,
        act_dim: int | None = None,
        create: bool = False,
        writer: bool = False,
    ) -> None:
        if task is not None and not isinstance(task, str):
            raise TypeError(f"task must be a string, got {type(task).__name__}")
        wanted = {"task": task, "obs_dim": _check_dim(obs_dim, "obs_dim"), "act_dim": _check_dim(act_dim, "act_dim")}
        self._path = Path(path)
        self._task: str | None = None
        self._obs_dim: int | None = None
        self._act_dim: int | None = None
        self._members: dict[str, Member] = {}
        self._records: dict[str, dict] = {}  # parsed member.json, by name
        self._lock: SharedDirectoryLock | None = None
        self._release: weakref.finalize | None = None
        if not self._manifest_path.exists() and not create:
            raise _missing(self._path)
        if create or writer:
            with self._writing(create_dir=create):
                if not self._manifest_path.exists():
                    self._create()
                self._apply(wanted)
        else:
            self._load()
            if any(value is not None and getattr(self, "_" + key) is None for key, value in wanted.items()):
                with self._writing():  # fixing the task or dims is a change: it takes the lock
                    self._apply(wanted)
            else:
                self._apply(wanted)

    # ------------------------------------------------------------------ properties
    @property
    def path(self) -> Path:
        return self._path

    @property
    def task(self) -> str | None:
        return self._task

    @property
    def obs_dim(self) -> int | None:
        return self._obs_dim

    @property
    def act_dim(self) -> int | None:
        return self._act_dim

    @property
    def writing(self) -> bool:
        """Whether this object holds the store's lock (see :meth:`close`)."""
        return self._lock is not None

    # ------------------------------------------------------------------ reading
    def members(self) -> list[Member]:
        """All members, in index order."""
        return [_public(m) for m in self._members.values()]

    def peers(self) -> list[FrozenMLP]:
        """The promoted members' policies, in index order: the peer set for the next learner.

        Each carries the member's state sample as ``policy.states`` (``None`` if it has none).
        """
        return [m.policy for m in self._members.values() if m.promoted]

    def weights_sha256(self, name: str) -> str:
        """The sha256 of member ``name``'s ``weights.npz`` (verified against the file when read).

        What a member records of each peer it trained against (``trained_against``), so that a
        peer later replaced under the same name is noticed.

        :param name: the member's name.
        :raises KeyError: no member of that name.
        """
        self._get(name)
        return self._records[name]["weights_sha256"]

    def __len__(self) -> int:
        return len(self._members)

    def __iter__(self) -> Iterator[Member]:
        return iter(self.members())

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name in self._members

    def __getitem__(self, key: str | int) -> Member:
        """A member by name, or by its ``index``.

        :raises KeyError: no member of that name.
        :raises IndexError: no member with that index.
        """
        if isinstance(key, str):
            return _public(self._get(key))
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            for member in self._members.values():
                if member.index == key:
                    return _public(member)
            raise IndexError(f"no member with index {key} in population {self._path} ({len(self)} members)")
        raise TypeError(f"population keys are member names or indices, got {type(key).__name__}")

    def __repr__(self) -> str:
        return f"Population({str(self._path)!r}, task={self._task!r}, members={len(self)}, peers={len(self.peers())})"

    # ------------------------------------------------------------------ the writer's lock
    def close(self) -> None:
        """Let go of the store's lock (if this object holds it); reading goes on working.

        The lock is dropped once no object of this process that writes the store holds it.
        A later change takes it again.
        """
        if self._release is not None:
            self._release()  # a weakref.finalize runs once: close() and garbage collection agree
        self._lock = self._release = None

    def __enter__(self) -> "Population":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @contextlib.contextmanager
    def _writing(self, create_dir: bool = False) -> Iterator[None]:
        """Hold the lock (taking it if needed), clean stale temporaries and re-read the store."""
        if self._lock is not None and self._lock.pid != os.getpid():  # a forked child: not its lock
            assert self._release is not None
            self._release.detach()
            self._lock = self._release = None
        if self._lock is None:
            self._take_lock(create_dir)
        assert self._lock is not None
        with self._lock.mutex:
            _check_members_dir(self._path)
            _remove_leftovers(self._path)
            if self._manifest_path.exists():
                self._load()
            yield

    def _take_lock(self, create_dir: bool) -> None:
        if create_dir:
            if self._path.exists() and not self._path.is_dir():
                raise PopulationError(f"{self._path} exists and is not a directory")
            _io("create the directory", self._path, lambda: self._path.mkdir(parents=True, exist_ok=True))
        try:
            shared = SharedDirectoryLock.join(self._path, what="population store")
        except LockedError as exc:
            raise PopulationLockedError(str(exc), self._path, exc.holder) from None
        except OSError as exc:
            raise _write_error("take the lock", self._path / LOCK_FILE, exc) from exc
        self._lock = shared
        self._release = weakref.finalize(self, shared.leave)

    # ------------------------------------------------------------------ writing
    def freeze(
        self,
        policy: Any,
        *,
        metadata: Mapping[str, Any] | None = None,
        promote: bool = True,
        name: str | None = None,
        obs_mean: Any = None,
        obs_std: Any = None,
        obs_clip: float | None = None,
        states: StateSample | None = None,
    ) -> Member:
        """Store a copy of ``policy`` as a new member (later training cannot change it).

        :param policy: a :class:`FrozenMLP`, or a torch ``nn.Sequential`` MLP (converted with
            :meth:`FrozenMLP.from_torch` using the ``obs_*`` arguments).
        :param metadata: free-form JSON-able record; ``"task"`` is checked against the store's
            task and filled in from it when missing.
        :param promote: add the member to the peer set.
        :param name: directory name (letters, digits, ``_.-``); default ``member_{index:03d}``.
        :param obs_mean: observation mean of a torch policy's normaliser.
        :param obs_std: observation standard deviation of a torch policy's normaliser.
        :param obs_clip: clip bound of a torch policy's normalised observations.
        :param states: the states the policy visited (its evaluation episodes), saved as
            ``states.npz`` and carried by its peer (the ``"state"`` metric); default: the
            sample a :class:`FrozenMLP` ``policy`` carries, if any.
        :returns: the committed member.
        :raises PopulationLockedError: another process writes the store.
        :raises PopulationWriteError: a file could not be written (named in the message).
        :raises PopulationError: bad or duplicate name, dims or task that differ from the store,
            metadata that cannot be stored, weights over the size limit.
        :raises TypeError: ``policy`` is neither kind, or ``obs_*`` given with a FrozenMLP.
        """
        sample = state_sample_of(policy) if states is None else states
        frozen = _copy_policy(policy, obs_mean, obs_std, obs_clip)
        if sample is not None:
            frozen = dataclasses.replace(frozen, states=sample)  # checks its type and size
        if metadata is not None and not isinstance(metadata, Mapping):
            raise TypeError(f"metadata must be a mapping, got {type(metadata).__name__}")
        with self._writing():
            index = max((m.index for m in self._members.values()), default=-1) + 1
            name = f"member_{index:03d}" if name is None else name
            self._check_new_member(name, frozen)
            meta = _jsonable(dict(metadata or {}), f"member {name!r}: metadata")
            task = self._check_task(name, meta)
            weights = npz_bytes(frozen.to_arrays())
            blob = None if sample is None else states_bytes(sample)
            record = member_record(name, index, frozen, meta, weights, blob)
            self._write_member_files(name, weights, record, blob)
            member = Member(name, index, frozen, meta, bool(promote))
            self._commit(
                {**self._members, name: member},
                task=task,
                obs_dim=frozen.obs_dim,
                act_dim=frozen.act_dim,
            )
            self._records[name] = record
        return _public(member)

    def _check_new_member(self, name: Any, frozen: FrozenMLP) -> None:
        if not isinstance(name, str) or not _NAME_RE.match(name):
            raise PopulationError(
                f"member name {name!r} is not allowed: use 1-128 letters, digits, '_', '.', '-' (not starting with '.', '_' or '-')"
            )
        if name in self._members:
            raise PopulationError(f"member {name!r} already exists in population {self._path}")
        for key, got in (("obs_dim", frozen.obs_dim), ("act_dim", frozen.act_dim)):
            stored = getattr(self, "_" + key)
            if stored is not None and stored != got:
                raise PopulationError(
                    f"member {name!r}: policy has {key}={got}, but population {self._path} holds {key}={stored}"
                )

    def _write_member_files(self, name: str, weights: bytes, record: dict, states: bytes | None = None) -> None:
        """The member's folder, written aside and moved into place whole (not yet in the manifest)."""
        _check_size(weights, MAX_WEIGHTS_BYTES, f"member {name!r}: {WEIGHTS}")
        if states is not None:
            _check_size(states, MAX_STATES_BYTES, f"member {name!r}: {STATES}")
        members_dir = self._path / MEMBERS_DIR
        _io("create the directory", members_dir, lambda: members_dir.mkdir(exist_ok=True))
        tmp = members_dir / f"{_TMP}{name}-{uuid.uuid4().hex[:12]}"
        _io("create the directory", tmp, tmp.mkdir)
        try:
            _write(tmp / WEIGHTS, weights)
            if states is not None:
                _write(tmp / STATES, states)
            _write(tmp / MEMBER_JSON, _dumps(record, f"member {name!r}: {MEMBER_JSON}"))
            final = members_dir / name
            _io("remove the uncommitted leftover", final, lambda: _remove_entry(final))
            _io(f"move {tmp} into place as", final, lambda: os.replace(tmp, final))
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        _fsync_dir(members_dir)

    def promote(self, name: str) -> None:
        """Add a member to the peer set.

        :param name: the member's name.
        :raises KeyError: no such member.
        :raises PopulationLockedError: another process writes the store.
        """
        self._set_promoted(name, True)

    def demote(self, name: str) -> None:
        """Remove a member from the peer set (it stays in the population).

        :param name: the member's name.
        :raises KeyError: no such member.
        :raises PopulationLockedError: another process writes the store.
        """
        self._set_promoted(name, False)

    def update_metadata(self, name: str, **fields: Any) -> None:
        """Merge ``fields`` into a member's metadata (atomic rewrite of its ``member.json``).

        :param name: the member's name.
        :param fields: entries to add or overwrite, e.g. evaluation results.
        :raises KeyError: no such member.
        :raises PopulationLockedError: another process writes the store.
        :raises PopulationError: a value cannot be stored, or ``task`` differs from the store's.
        """
        with self._writing():
            member = self._get(name)
            meta = {**member.metadata, **_jsonable(fields, f"member {name!r}: metadata")}
            if "task" in fields:
                self._check_task(name, meta)
            record = {**self._records[name], "metadata": meta}  # the checksum does not cover metadata
            _write(self._path / MEMBERS_DIR / name / MEMBER_JSON, _dumps(record, f"member {name!r}: {MEMBER_JSON}"))
            self._members[name] = dataclasses.replace(member, metadata=meta)
            self._records[name] = record

    # ------------------------------------------------------------------ internals
    @property
    def _manifest_path(self) -> Path:
        return self._path / MANIFEST

    def _get(self, name: str) -> Member:
        try:
            return self._members[name]
        except KeyError:
            raise KeyError(f"no member {name!r} in population {self._path}; members: {list(self._members)}") from None

    def _set_promoted(self, name: str, promoted: bool) -> None:
        with self._writing():
            member = self._get(name)
            if member.promoted != promoted:
                self._commit({**self._members, name: dataclasses.replace(member, promoted=promoted)})

    def _apply(self, wanted: Mapping[str, Any]) -> None:
        """Check the given task/dims against the store; record those it has none of yet."""
        changed = False
        for key, value in wanted.items():
            stored = getattr(self, "_" + key)
            if value is None:
                continue
            if stored is None:
                setattr(self, "_" + key, value)
                changed = True
            elif stored != value:
                raise PopulationError(f"population at {self._path} holds {key}={stored!r}, but {key}={value!r} was given")
        if changed:
            self._commit(self._members)

    def _check_task(self, name: str, meta: dict) -> str | None:
        """Check ``meta["task"]`` against the store (filling it in); return the store's task after commit."""
        if "task" not in meta:
            if self._task is not None:
                meta["task"] = self._task
            return self._task
        if not isinstance(meta["task"], str):
            raise PopulationError(f"member {name!r}: metadata task must be a string, got {meta['task']!r}")
        if self._task is not None and meta["task"] != self._task:
            raise PopulationError(
                f"member {name!r}: metadata task {meta['task']!r} differs from population task {self._task!r}"
            )
        return self._task if self._task is not None else meta["task"]

    def _commit(self, members: Mapping[str, Member], *, task=None, obs_dim=None, act_dim=None) -> None:
        """Write the manifest (the commit point), then adopt the new state in memory."""
        task = self._task if task is None else task
        obs_dim = self._obs_dim if obs_dim is None else obs_dim
        act_dim = self._act_dim if act_dim is None else act_dim
        ordered = sorted(members.values(), key=lambda m: m.index)
        manifest = {
            "format": FORMAT,
            "version": VERSION,
            "task": task,
            "obs_dim": obs_dim,
            "act_dim": act_dim,
            "members": [{"name": m.name, "index": m.index, "promoted": m.promoted} for m in ordered],
        }
        _write(self._manifest_path, _dumps(manifest, MANIFEST))
        self._task, self._obs_dim, self._act_dim = task, obs_dim, act_dim
        self._members = {m.name: m for m in ordered}

    def _create(self) -> None:
        own = {MEMBERS_DIR, LOCK_FILE}
        others = [p.name for p in self._path.iterdir() if p.name not in own and not p.name.startswith(_TMP)]
        if others:
            raise PopulationError(f"{self._path} is not empty and has no {MANIFEST}: not a population store ({others[:5]})")
        members_dir = self._path / MEMBERS_DIR
        if members_dir.is_dir():
            stray = [p.name for p in members_dir.iterdir() if not p.name.startswith(_TMP)]
            if stray:
                raise PopulationError(f"{self._path / MANIFEST} is missing, but {members_dir} holds {stray[:5]}")
        _io("create the directory", members_dir, lambda: members_dir.mkdir(exist_ok=True))
        self._commit({})

    def _load(self) -> None:
        """Re-read the manifest and every listed member from disk, verifying them."""
        manifest = read_manifest(self._path)
        _check_members_dir(self._path)
        members: dict[str, Member] = {}
        records: dict[str, dict] = {}
        for entry in manifest["members"]:
            policy, record, _ = read_member(self._path / MEMBERS_DIR / entry["name"], entry, self._path)
            _check_dims(policy, entry["name"], self._path / MEMBERS_DIR / entry["name"], manifest)
            members[entry["name"]] = Member(entry["name"], entry["index"], policy, record["metadata"], entry["promoted"])
            records[entry["name"]] = record
        self._task, self._obs_dim, self._act_dim = manifest["task"], manifest["obs_dim"], manifest["act_dim"]
        self._members, self._records = members, records


# ---------------------------------------------------------------------- the manifest
def read_manifest(store: Path, versions: tuple[int, ...] = (VERSION,)) -> dict:
    """The store's manifest, checked; members sorted by index.

    :param store: the store's directory.
    :param versions: the format versions accepted (the migration also reads older ones).
    :raises OldFormatError: an older version that the migration can bring up to date.
    :raises PopulationError: a missing, unreadable or invalid manifest.
    """
    path = store / MANIFEST
    try:
        data = json.loads(read_regular_file(path, MAX_JSON_BYTES).decode("utf-8"))
    except FileNotFoundError:
        raise PopulationError(f"{path}: {MANIFEST} is missing") from None
    except UnsafeFileError as exc:
        raise PopulationError(f"{path} {exc}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PopulationError(f"{path}: {MANIFEST} is not readable JSON ({exc})") from exc
    if isinstance(data, dict) and data.get("format") == FORMAT and data.get("version") not in versions:
        if data.get("version") in MIGRATABLE_VERSIONS:
            raise OldFormatError(
                f"population store {store} is in format version {data['version']}, whose checksums do not cover "
                f"the members' architecture; migrate it once with: {migrate_command(store)}",
                store,
                data["version"],
            )
    problem = _manifest_problem(data, versions)
    if problem:
        raise PopulationError(f"{path}: {MANIFEST} is invalid: {problem}")
    data["members"] = sorted(data["members"], key=lambda e: e["index"])
    return data


def _manifest_problem(data: Any, versions: tuple[int, ...]) -> str | None:
    if not isinstance(data, dict):
        return "the top level is not an object"
    if data.get("format") != FORMAT:
        return f"format is {data.get('format')!r}, expected {FORMAT!r}"
    if data.get("version") not in versions:
        return f"version {data.get('version')!r} is not supported (this code reads version {VERSION})"
    if data.get("task") is not None and not isinstance(data["task"], str):
        return f"task {data['task']!r} is not a string"
    for key in ("obs_dim", "act_dim"):
        if data.get(key) is not None and not _is_int(data[key], 1):
            return f"{key} {data[key]!r} is not a positive integer"
    entries = data.get("members")
    if not isinstance(entries, list):
        return "members is not a list"
    names, indices = set(), set()
    for entry in entries:
        if not (
            isinstance(entry, dict)
            and isinstance(entry.get("name"), str)
            and _NAME_RE.match(entry["name"])
            and _is_int(entry.get("index"), 0)
            and isinstance(entry.get("promoted"), bool)
        ):
            return f"member entry {entry!r} needs a valid name, an index >= 0 and a boolean promoted"
        if entry["name"] in names or entry["index"] in indices:
            return f"member entry {entry!r} repeats a name or an index"
        names.add(entry["name"])
        indices.add(entry["index"])
    if entries and (data.get("obs_dim") is None or data.get("act_dim") is None):
        return "obs_dim and act_dim must be set when there are members"
    return None


def _check_dims(policy: FrozenMLP, name: str, folder: Path, manifest: dict) -> None:
    if (policy.obs_dim, policy.act_dim) != (manifest["obs_dim"], manifest["act_dim"]):
        raise PopulationError(
            f"population member {name!r}: {folder / WEIGHTS} has obs_dim={policy.obs_dim}, act_dim={policy.act_dim}; "
            f"the population holds obs_dim={manifest['obs_dim']}, act_dim={manifest['act_dim']}"
        )


# ---------------------------------------------------------------------- the writer's housekeeping
def _check_members_dir(store: Path) -> None:
    """``members/`` must be the store's own folder: nothing is read or deleted through a link."""
    problem = entry_problem(store / MEMBERS_DIR, "members")
    if problem:
        raise PopulationError(f"population store {store}: {store / MEMBERS_DIR} {problem}")


def _remove_leftovers(store: Path) -> None:
    """Remove stale ``.tmp-*`` entries; only the lock holder calls this (nobody else writes them)."""
    for folder in (store, store / MEMBERS_DIR):
        if entry_problem(folder) or not folder.is_dir():
            continue
        for entry in folder.iterdir():
            if entry.name.startswith(_TMP):
                try:
                    _remove_entry(entry)
                except OSError:
                    pass  # e.g. a read-only store: leftovers are ignored anyway


def _remove_entry(path: Path) -> None:
    """Remove a file, a link (not what it points to) or a folder; nothing if it is missing."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    if stat.S_ISDIR(mode):
        shutil.rmtree(path)
    else:
        path.unlink()


def _write(path: Path, data: bytes) -> None:
    _io("write", path, lambda: atomic_write_bytes(path, data))


def _io(operation: str, path: Path, action) -> None:
    """Run ``action``; an OSError becomes a PopulationWriteError naming ``operation`` and ``path``."""
    try:
        action()
    except PopulationError:
        raise
    except OSError as exc:
        raise _write_error(operation, path, exc) from exc


def _write_error(operation: str, path: Path, exc: OSError) -> PopulationWriteError:
    reason = exc.strerror or str(exc)
    if exc.strerror and exc.filename and os.fspath(exc.filename) != os.fspath(path):
        reason = str(exc)
    return PopulationWriteError(f"population store: cannot {operation} {path}: {reason}", exc.errno, path)


def _check_size(data: bytes, limit: int, what: str) -> None:
    if len(data) > limit:
        raise PopulationError(f"{what} would be {len(data)} bytes, more than the store's limit of {limit}")


# ---------------------------------------------------------------------- helpers
def _missing(path: Path) -> MissingPopulationError:
    """Why ``path`` cannot be opened, with a hint when it is a run directory holding a store."""
    members = path / MEMBERS_DIR
    real = members.is_dir() and not entry_problem(members)
    stray = sorted(p.name for p in members.iterdir() if not p.name.startswith(_TMP)) if real else []
    if stray:  # not a typo: a store that lost its manifest
        return MissingPopulationError(
            f"no population store at {path}: {MANIFEST} is missing, but {members} holds {stray[:5]} (a damaged store)",
            path,
            damaged=True,
        )
    message = (
        f"no population store at {path} (no {MANIFEST}): check the path; a training run creates its store, "
        f"and Population(path, create=True) makes an empty one"
    )
    suggestion = path / "population" if (path / "population" / MANIFEST).is_file() else None
    if suggestion is not None:
        message += f"; did you mean {suggestion}?"
    return MissingPopulationError(message, path, suggestion=suggestion)


def _copy_policy(policy: Any, obs_mean: Any, obs_std: Any, obs_clip: float | None) -> FrozenMLP:
    if isinstance(policy, FrozenMLP):
        if obs_mean is not None or obs_std is not None or obs_clip is not None:
            raise TypeError("obs_mean/obs_std/obs_clip are for torch policies; a FrozenMLP carries its own")
        return FrozenMLP.from_arrays(policy.to_arrays(), policy.activations, policy.obs_clip)
    try:
        return FrozenMLP.from_torch(policy, obs_mean=obs_mean, obs_std=obs_std, obs_clip=obs_clip)
    except TypeError:
        raise TypeError(
            f"freeze() takes a FrozenMLP or a torch nn.Sequential MLP, got {type(policy).__name__}"
        ) from None


def _public(member: Member) -> Member:
    """A copy whose metadata the caller may mutate without touching the store's view."""
    return dataclasses.replace(member, metadata=copy.deepcopy(member.metadata))


def _jsonable(value: Any, where: str) -> Any:
    """Plain JSON types (the project's one rule, :mod:`~ipd_zoo.fileio.jsonio`), or a PopulationError."""
    try:
        return to_jsonable(value, where)
    except TypeError as exc:
        raise PopulationError(str(exc)) from None


def _is_int(value: Any, minimum: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= minimum


def _check_dim(value: Any, name: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _dumps(data: Any, what: str) -> bytes:
    text = dumps(data)
    _check_size(text, MAX_JSON_BYTES, what)
    return text
