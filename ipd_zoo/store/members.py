"""One member folder on disk: ``member.json`` and ``weights.npz``, their checksum and verification.

Format version 2 (current): ``member.json`` records ``"version": 2``, ``weights_sha256`` (the
digest of ``weights.npz``) and ``sha256``, the digest of everything that decides what the
member computes (:func:`member_checksum`: the architecture and the weights). Version 1 (no
``version`` key) had only the weights' digest, so an edited ``obs_clip`` or activation went
unnoticed; it is read only by the migration (:mod:`ipd_zoo.store.migrate`).

A member may also hold ``states.npz``, the states it visited (:mod:`ipd_zoo.store.states_file`),
recorded as ``states_sha256``; members without one load as before.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import zipfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..peers.frozen import FrozenMLP
from .errors import OldFormatError, PopulationError, migrate_command
from .files import MAX_JSON_BYTES, MAX_WEIGHTS_BYTES, UnsafeFileError, entry_problem, read_regular_file
from .states_file import STATES_SHA256, read_states

__all__ = ["MEMBER_VERSION", "WEIGHTS", "MEMBER_JSON", "member_checksum", "member_record", "read_member", "npz_bytes"]

MEMBER_VERSION = 2
WEIGHTS = "weights.npz"
MEMBER_JSON = "member.json"


def canonical_json(value: Any) -> bytes:
    """``value`` as canonical JSON: sorted keys, no spaces, ASCII (the same bytes every time)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode()


def member_checksum(architecture: Mapping[str, Any], weights: bytes) -> str:
    """The sha256 of the architecture's canonical JSON, a newline, and the bytes of ``weights.npz``.

    :param architecture: :attr:`FrozenMLP.architecture`, as recorded in ``member.json``.
    :param weights: the content of ``weights.npz``.
    """
    digest = hashlib.sha256(canonical_json(dict(architecture)))
    digest.update(b"\n")  # canonical JSON has no newline: the split is unambiguous
    digest.update(weights)
    return digest.hexdigest()


def member_record(
    name: str, index: int, policy: FrozenMLP, metadata: dict, weights: bytes, states: bytes | None = None
) -> dict:
    """The content of a version-2 ``member.json``.

    :param name: the member's name.
    :param index: its index.
    :param policy: the policy ``weights`` holds.
    :param metadata: plain-JSON metadata.
    :param weights: the content of ``weights.npz``.
    :param states: the content of ``states.npz`` (its digest is recorded), or ``None``.
    """
    architecture = policy.architecture
    record = {
        "version": MEMBER_VERSION,
        "name": name,
        "index": index,
        "architecture": architecture,
        "metadata": metadata,
        "weights_sha256": hashlib.sha256(weights).hexdigest(),
        "sha256": member_checksum(architecture, weights),
    }
    if states is not None:
        record[STATES_SHA256] = hashlib.sha256(states).hexdigest()
    return record


def npz_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    """``arrays`` as the bytes of an uncompressed ``.npz``."""
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


def read_member(
    folder: Path, entry: Mapping[str, Any], store: Path, *, old_format: bool = False
) -> tuple[FrozenMLP, dict, bytes]:
    """Read and verify one member: its record, checksum, and the policy its weights rebuild.

    :param folder: ``members/<name>``.
    :param entry: the manifest's entry (``name``, ``index``).
    :param store: the store (for the migration command in an error).
    :param old_format: also accept a version-1 record (the migration's reading).
    :returns: the policy, the parsed ``member.json`` and the bytes of ``weights.npz``.
    :raises OldFormatError: a version-1 member and ``old_format`` is off.
    :raises PopulationError: anything else wrong, naming the member and the file.
    """
    name = entry["name"]

    def fail(file: str, problem: str) -> PopulationError:
        return PopulationError(f"population member {name!r}: {folder / file} {problem}")

    problem = entry_problem(folder, "members")
    if problem:
        raise PopulationError(f"population member {name!r}: {folder} {problem}")
    record = _read_json(folder / MEMBER_JSON, fail)
    version = record.get("version", 1) if isinstance(record, dict) else None
    if version == 1 and not old_format:
        raise OldFormatError(
            f"population member {name!r}: {folder / MEMBER_JSON} is in format version 1, whose checksum does "
            f"not cover the architecture; migrate the store with: {migrate_command(store)}",
            store,
            1,
        )
    arch = record.get("architecture") if isinstance(record, dict) else None
    if not (
        version in (1, MEMBER_VERSION)
        and isinstance(arch, dict)
        and isinstance(arch.get("activations"), list)
        and all(isinstance(a, str) for a in arch["activations"])
        and isinstance(arch.get("layer_sizes"), list)
        and (arch.get("obs_clip") is None or _is_number(arch["obs_clip"]))
        and isinstance(record.get("metadata"), dict)
        and isinstance(record.get("sha256"), str)
    ):
        raise fail(MEMBER_JSON, f"lacks a valid version, architecture, metadata or sha256 (version {version!r})")
    if record.get("name") != name or record.get("index") != entry["index"]:
        raise fail(
            MEMBER_JSON,
            f"records name {record.get('name')!r} / index {record.get('index')!r}, "
            f"but the manifest lists {name!r} / {entry['index']}",
        )
    blob = _read_weights(folder / WEIGHTS, fail)
    _verify_checksum(record, version, blob, fail)
    policy = _rebuild(blob, arch, fail)
    if version == MEMBER_VERSION and policy.architecture != arch:
        raise fail(WEIGHTS, f"rebuilds the architecture {policy.architecture}, but {MEMBER_JSON} records {arch}")
    if list(policy.layer_sizes) != arch["layer_sizes"]:
        raise fail(WEIGHTS, f"has layer sizes {list(policy.layer_sizes)}, {MEMBER_JSON} records {arch['layer_sizes']}")
    states = read_states(folder, record, policy.obs_dim, fail)
    if states is not None:  # the peer carries its states wherever it goes (the "state" metric)
        policy = dataclasses.replace(policy, states=states)
    return policy, record, blob


def _read_json(path: Path, fail) -> Any:
    try:
        return json.loads(read_regular_file(path, MAX_JSON_BYTES).decode("utf-8"))
    except FileNotFoundError:
        raise fail(path.name, "is missing") from None
    except UnsafeFileError as exc:
        raise fail(path.name, str(exc)) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise fail(path.name, f"is not readable JSON ({exc})") from exc


def _read_weights(path: Path, fail) -> bytes:
    try:
        return read_regular_file(path, MAX_WEIGHTS_BYTES)
    except FileNotFoundError:
        raise fail(WEIGHTS, "is missing") from None
    except UnsafeFileError as exc:
        raise fail(WEIGHTS, str(exc)) from None
    except OSError as exc:
        raise fail(WEIGHTS, f"cannot be read ({exc})") from exc


def _verify_checksum(record: dict, version: int, blob: bytes, fail) -> None:
    weights_digest = hashlib.sha256(blob).hexdigest()
    if version == 1:
        if weights_digest != record["sha256"]:
            raise fail(WEIGHTS, f"is corrupt: sha256 {weights_digest} does not match {record['sha256']} in {MEMBER_JSON}")
        return
    if record.get("weights_sha256") != weights_digest:
        raise fail(
            WEIGHTS,
            f"is corrupt: sha256 {weights_digest} does not match weights_sha256 {record.get('weights_sha256')} "
            f"in {MEMBER_JSON}",
        )
    if member_checksum(record["architecture"], blob) != record["sha256"]:
        raise fail(
            MEMBER_JSON,
            "was edited: its architecture no longer matches the sha256 recorded when the member was frozen",
        )


def _rebuild(blob: bytes, arch: dict, fail) -> FrozenMLP:
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as archive:  # a small archive may unpack to a huge one
            unpacked = sum(info.file_size for info in archive.infolist())
        if unpacked > MAX_WEIGHTS_BYTES:
            raise ValueError(f"its arrays unpack to {unpacked} bytes, more than the store's limit of {MAX_WEIGHTS_BYTES}")
        with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
        return FrozenMLP.from_arrays(arrays, arch["activations"], arch["obs_clip"])
    except Exception as exc:  # noqa: BLE001 - any parse failure is corruption
        raise fail(WEIGHTS, f"does not hold a valid frozen MLP ({type(exc).__name__}: {exc})") from exc


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
