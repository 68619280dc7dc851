"""Population store: a directory of frozen policies, some of which are the peers of the next learner.

Interior Policy Differentiation trains policies one after another; each new learner must be
different from the policies before it. Finished policies are *frozen* into this store, and the
*promoted* ones form the peer set handed to the next learner (:meth:`Population.peers`).

Layout on disk::

    <path>/
        manifest.json           {"format": "ipd-zoo-population", "version": 1,
                                 "task": str | null, "obs_dim": int | null, "act_dim": int | null,
                                 "members": [{"name", "index", "promoted"}, ...]}
        members/<name>/
            weights.npz         FrozenMLP.to_arrays()
            member.json         {"name", "index", "architecture", "metadata", "sha256"}

``architecture`` is :attr:`FrozenMLP.architecture` (layer sizes, activations, ``obs_clip``);
``sha256`` is the digest of ``weights.npz``.

Commit protocol. Every file is written to a temporary file in its own directory, flushed,
``fsync``-ed and moved into place with ``os.replace``. A new member is built in a temporary
directory inside ``members/`` and renamed to ``members/<name>``; only then is it listed in the
manifest, which is written last. The manifest is the single source of truth: a crash at any
point leaves the previously committed members readable. Leftover temporary entries (names
starting with ``.tmp-``) are removed when the store is next opened; a member directory that the
manifest does not list is ignored (and replaced if a member of that name is frozen later).

Loading verifies everything: the manifest's structure, each member's ``member.json``, the sha256
of its ``weights.npz`` and that the weights rebuild the recorded architecture. Any problem raises
:class:`PopulationError` naming the member and the file (or ``manifest.json``).

Metadata is free-form JSON. numpy scalars and arrays are converted to Python numbers and lists,
tuples to lists and paths to strings. Non-finite floats (NaN, +-inf) are stored as ``null``
(JSON has no representation for them), so e.g. ``final_return=float("nan")`` reads back as ``None``.
Values of any other type raise :class:`PopulationError`.

The store has no locking: use one writer at a time. Each mutating call re-reads the store from
disk first, so sequential writers through different :class:`Population` objects do not lose
each other's members; reads are served from memory (open the store again to see other writers).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import io
import json
import os
import re
import shutil
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from .jsonio import dumps, to_jsonable
from .atomic import TMP_PREFIX as _TMP
from .atomic import atomic_write_bytes as _atomic_write
from .atomic import fsync_dir as _fsync_dir
from ..peers.frozen import FrozenMLP

__all__ = ["Population", "Member", "PopulationError", "MissingPopulationError"]

FORMAT = "ipd-zoo-population"
VERSION = 1
MANIFEST = "manifest.json"
MEMBERS_DIR = "members"
WEIGHTS = "weights.npz"
MEMBER_JSON = "member.json"
_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}\Z")


class PopulationError(ValueError):
    """A corrupt or mismatched store or member; the message names the member/file and the problem."""


class MissingPopulationError(PopulationError, FileNotFoundError):
    """No store at the path that was opened for reading (also a ``FileNotFoundError``)."""


@dataclass(frozen=True)
class Member:
    """One frozen policy of a population.

    :param name: directory name under ``members/``, e.g. ``"member_000"``.
    :param index: position in the population (order of freezing).
    :param policy: the frozen policy.
    :param metadata: free-form JSON (task, method, threshold, seed, final_return, ...).
    :param promoted: whether the member is in the peer set.
    """

    name: str
    index: int
    policy: FrozenMLP
    metadata: dict
    promoted: bool


class Population:
    """A directory store of frozen policies (see the module docstring for the layout).

    :param path: the store's directory.
    :param task: task id; checked against the store, or fixes it when the store has none yet.
    :param obs_dim: observation size; checked against the store, or fixes it.
    :param act_dim: action size; checked against the store, or fixes it.
    :param create: create the store when ``path`` holds none. Off by default, so that a
        mistyped path is an error rather than a new, empty store.
    :raises MissingPopulationError: ``create=False`` and there is no store at ``path``
        (a :class:`PopulationError` and a ``FileNotFoundError``).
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
        if not (self._path / MANIFEST).exists():
            if not create:
                raise MissingPopulationError(_missing_message(self._path))
            self._create()
        self._remove_leftovers()
        self._load()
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

    # ------------------------------------------------------------------ reading
    def members(self) -> list[Member]:
        """All members, in index order."""
        return [_public(m) for m in self._members.values()]

    def peers(self) -> list[FrozenMLP]:
        """The promoted members' policies, in index order: the peer set for the next learner."""
        return [m.policy for m in self._members.values() if m.promoted]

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
        :returns: the committed member.
        :raises PopulationError: bad or duplicate name, dims or task that differ from the store,
            metadata that cannot be stored.
        :raises TypeError: ``policy`` is neither kind, or ``obs_*`` given with a FrozenMLP.
        """
        frozen = _copy_policy(policy, obs_mean, obs_std, obs_clip)
        self._load()
        index = max((m.index for m in self._members.values()), default=-1) + 1
        name = f"member_{index:03d}" if name is None else name
        self._check_new_member(name, frozen)
        if metadata is not None and not isinstance(metadata, Mapping):
            raise TypeError(f"metadata must be a mapping, got {type(metadata).__name__}")
        meta = _jsonable(dict(metadata or {}), f"member {name!r}: metadata")
        task = self._check_task(name, meta)

        weights = _npz_bytes(frozen.to_arrays())
        record = {
            "name": name,
            "index": index,
            "architecture": frozen.architecture,
            "metadata": meta,
            "sha256": hashlib.sha256(weights).hexdigest(),
        }
        self._write_member_files(name, weights, record)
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

    def _write_member_files(self, name: str, weights: bytes, record: dict) -> None:
        """The member's folder, written aside and moved into place whole (not yet in the manifest)."""
        members_dir = self._path / MEMBERS_DIR
        members_dir.mkdir(exist_ok=True)
        tmp = members_dir / f"{_TMP}{name}-{uuid.uuid4().hex[:12]}"
        tmp.mkdir()
        try:
            _atomic_write(tmp / WEIGHTS, weights)
            _atomic_write(tmp / MEMBER_JSON, _dumps(record))
            final = members_dir / name
            if final.exists():  # uncommitted leftover of an earlier crash: not in the manifest
                shutil.rmtree(final)
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        _fsync_dir(members_dir)

    def promote(self, name: str) -> None:
        """Add a member to the peer set.

        :param name: the member's name.
        :raises KeyError: no such member.
        """
        self._set_promoted(name, True)

    def demote(self, name: str) -> None:
        """Remove a member from the peer set (it stays in the population).

        :param name: the member's name.
        :raises KeyError: no such member.
        """
        self._set_promoted(name, False)

    def update_metadata(self, name: str, **fields: Any) -> None:
        """Merge ``fields`` into a member's metadata (atomic rewrite of its ``member.json``).

        :param name: the member's name.
        :param fields: entries to add or overwrite, e.g. evaluation results.
        :raises KeyError: no such member.
        :raises PopulationError: a value cannot be stored, or ``task`` differs from the store's.
        """
        self._load()
        member = self._get(name)
        meta = {**member.metadata, **_jsonable(fields, f"member {name!r}: metadata")}
        if "task" in fields:
            self._check_task(name, meta)
        record = {**self._records[name], "metadata": meta}
        _atomic_write(self._path / MEMBERS_DIR / name / MEMBER_JSON, _dumps(record))
        self._members[name] = dataclasses.replace(member, metadata=meta)
        self._records[name] = record

    # ------------------------------------------------------------------ internals
    def _get(self, name: str) -> Member:
        try:
            return self._members[name]
        except KeyError:
            raise KeyError(f"no member {name!r} in population {self._path}; members: {list(self._members)}") from None

    def _set_promoted(self, name: str, promoted: bool) -> None:
        self._load()
        member = self._get(name)
        if member.promoted != promoted:
            self._commit({**self._members, name: dataclasses.replace(member, promoted=promoted)})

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
        _atomic_write(self._path / MANIFEST, _dumps(manifest))
        self._task, self._obs_dim, self._act_dim = task, obs_dim, act_dim
        self._members = {m.name: m for m in ordered}

    def _create(self) -> None:
        if self._path.exists() and not self._path.is_dir():
            raise PopulationError(f"{self._path} exists and is not a directory")
        self._path.mkdir(parents=True, exist_ok=True)
        others = [p.name for p in self._path.iterdir() if p.name != MEMBERS_DIR and not p.name.startswith(_TMP)]
        if others:
            raise PopulationError(f"{self._path} is not empty and has no {MANIFEST}: not a population store ({others[:5]})")
        members_dir = self._path / MEMBERS_DIR
        if members_dir.is_dir():
            stray = [p.name for p in members_dir.iterdir() if not p.name.startswith(_TMP)]
            if stray:
                raise PopulationError(f"{self._path / MANIFEST} is missing, but {members_dir} holds {stray[:5]}")
        members_dir.mkdir(exist_ok=True)
        self._commit({})

    def _remove_leftovers(self) -> None:
        for folder in (self._path, self._path / MEMBERS_DIR):
            if not folder.is_dir():
                continue
            for entry in folder.iterdir():
                if entry.name.startswith(_TMP):
                    try:
                        if entry.is_dir() and not entry.is_symlink():
                            shutil.rmtree(entry)
                        else:
                            entry.unlink()
                    except OSError:
                        pass  # e.g. a read-only store: leftovers are ignored anyway

    def _load(self) -> None:
        """Re-read the manifest and every listed member from disk, verifying them."""
        manifest = _read_manifest(self._path / MANIFEST)
        members: dict[str, Member] = {}
        records: dict[str, dict] = {}
        for entry in manifest["members"]:
            member, record = _load_member(self._path / MEMBERS_DIR / entry["name"], entry, manifest)
            members[member.name] = member
            records[member.name] = record
        self._task, self._obs_dim, self._act_dim = manifest["task"], manifest["obs_dim"], manifest["act_dim"]
        self._members, self._records = members, records


# ---------------------------------------------------------------------- loading and validation
def _read_manifest(path: Path) -> dict:
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise PopulationError(f"{path}: {MANIFEST} is missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PopulationError(f"{path}: {MANIFEST} is not readable JSON ({exc})") from exc
    problem = _manifest_problem(data)
    if problem:
        raise PopulationError(f"{path}: {MANIFEST} is invalid: {problem}")
    data["members"] = sorted(data["members"], key=lambda e: e["index"])
    return data


def _manifest_problem(data: Any) -> str | None:
    if not isinstance(data, dict):
        return "the top level is not an object"
    if data.get("format") != FORMAT:
        return f"format is {data.get('format')!r}, expected {FORMAT!r}"
    if data.get("version") != VERSION:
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


def _load_member(folder: Path, entry: dict, manifest: dict) -> tuple[Member, dict]:
    name = entry["name"]

    def fail(file: str, problem: str) -> PopulationError:
        return PopulationError(f"population member {name!r}: {folder / file} {problem}")

    try:
        record = json.loads((folder / MEMBER_JSON).read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise fail(MEMBER_JSON, "is missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise fail(MEMBER_JSON, f"is not readable JSON ({exc})") from exc
    arch = record.get("architecture") if isinstance(record, dict) else None
    if not (
        isinstance(arch, dict)
        and isinstance(arch.get("activations"), list)
        and isinstance(arch.get("layer_sizes"), list)
        and (arch.get("obs_clip") is None or isinstance(arch["obs_clip"], (int, float)))
        and isinstance(record.get("metadata"), dict)
        and isinstance(record.get("sha256"), str)
    ):
        raise fail(MEMBER_JSON, "lacks a valid architecture, metadata or sha256")
    if record.get("name") != name or record.get("index") != entry["index"]:
        raise fail(
            MEMBER_JSON,
            f"records name {record.get('name')!r} / index {record.get('index')!r}, "
            f"but the manifest lists {name!r} / {entry['index']}",
        )
    try:
        blob = (folder / WEIGHTS).read_bytes()
    except FileNotFoundError:
        raise fail(WEIGHTS, "is missing") from None
    except OSError as exc:
        raise fail(WEIGHTS, f"cannot be read ({exc})") from exc
    digest = hashlib.sha256(blob).hexdigest()
    if digest != record["sha256"]:
        raise fail(WEIGHTS, f"is corrupt: sha256 {digest} does not match {record['sha256']} in {MEMBER_JSON}")
    try:
        with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
        policy = FrozenMLP.from_arrays(arrays, arch["activations"], arch["obs_clip"])
    except Exception as exc:  # noqa: BLE001 - any parse failure is corruption
        raise fail(WEIGHTS, f"does not hold a valid frozen MLP ({type(exc).__name__}: {exc})") from exc
    if list(policy.layer_sizes) != arch["layer_sizes"]:
        raise fail(WEIGHTS, f"has layer sizes {list(policy.layer_sizes)}, {MEMBER_JSON} records {arch['layer_sizes']}")
    if (policy.obs_dim, policy.act_dim) != (manifest["obs_dim"], manifest["act_dim"]):
        raise fail(
            WEIGHTS,
            f"has obs_dim={policy.obs_dim}, act_dim={policy.act_dim}; the population holds "
            f"obs_dim={manifest['obs_dim']}, act_dim={manifest['act_dim']}",
        )
    return Member(name, entry["index"], policy, record["metadata"], entry["promoted"]), record


# ---------------------------------------------------------------------- helpers
def _missing_message(path: Path) -> str:
    """Why ``path`` cannot be opened, with a hint when it is a run directory holding a store."""
    members = path / MEMBERS_DIR
    stray = sorted(p.name for p in members.iterdir() if not p.name.startswith(_TMP)) if members.is_dir() else []
    if stray:  # not a typo: a store that lost its manifest
        return f"no population store at {path}: {MANIFEST} is missing, but {members} holds {stray[:5]} (a damaged store)"
    message = f"no population store at {path} (no {MANIFEST}); pass create=True to make one"
    if (path / "population" / MANIFEST).is_file():
        message += f"; did you mean {path / 'population'}?"
    return message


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
    """Plain JSON types (the project's one rule, :mod:`~ipd_zoo.store.jsonio`), or a PopulationError."""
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


def _dumps(data: Any) -> bytes:
    return dumps(data)


def _npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()
