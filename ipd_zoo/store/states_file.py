"""A member's ``states.npz``: the sample of states it visited (:class:`~ipd_zoo.peers.StateSample`).

Optional (members frozen before it existed, or without a sample, have none). When present,
``member.json`` records its digest as ``states_sha256``; reading verifies the digest, reads no
pickle, bounds the file and what its arrays unpack to, and validates the arrays.
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from pathlib import Path
from typing import Callable

import numpy as np

from ..peers.states import StateSample
from .errors import PopulationError
from .files import UnsafeFileError, read_regular_file

__all__ = ["MAX_STATES_BYTES", "STATES", "STATES_SHA256", "read_states", "states_bytes"]

STATES = "states.npz"
#: The key of its digest in ``member.json``.
STATES_SHA256 = "states_sha256"
#: Largest ``states.npz`` the store reads or writes, and the most its arrays may unpack to.
MAX_STATES_BYTES = 64 << 20

Fail = Callable[[str, str], PopulationError]


def states_bytes(sample: StateSample) -> bytes:
    """``sample`` as the bytes of an uncompressed ``.npz`` (no pickled objects)."""
    buffer = io.BytesIO()
    np.savez(buffer, **sample.to_arrays())
    return buffer.getvalue()


def read_states(folder: Path, record: dict, obs_dim: int, fail: Fail) -> StateSample | None:
    """The member's sample, verified; ``None`` when ``member.json`` records none and there is no file.

    :param folder: ``members/<name>``.
    :param record: the parsed ``member.json``.
    :param obs_dim: the member's observation size, which the sample must match.
    :param fail: ``fail(file, problem)`` builds the error naming the member and the file.
    :raises PopulationError: a missing, unrecorded, corrupt, pickled or invalid sample.
    """
    digest = record.get(STATES_SHA256)
    path = folder / STATES
    try:
        blob = read_regular_file(path, MAX_STATES_BYTES)
    except FileNotFoundError:
        if digest is None:
            return None  # a member without a sample (e.g. from a store older than samples)
        raise fail(STATES, f"is missing, but member.json records its {STATES_SHA256}") from None
    except UnsafeFileError as exc:
        raise fail(STATES, str(exc)) from None
    except OSError as exc:
        raise fail(STATES, f"cannot be read ({exc})") from exc
    if not isinstance(digest, str):
        raise fail(STATES, f"is not recorded in member.json (no {STATES_SHA256}): it was not written with the member")
    actual = hashlib.sha256(blob).hexdigest()
    if actual != digest:
        raise fail(STATES, f"is corrupt: sha256 {actual} does not match {STATES_SHA256} {digest} in member.json")
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as archive:
            unpacked = sum(info.file_size for info in archive.infolist())
        if unpacked > MAX_STATES_BYTES:
            raise ValueError(f"its arrays unpack to {unpacked} bytes, more than the store's limit of {MAX_STATES_BYTES}")
        with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
        sample = StateSample.from_arrays(arrays)
    except Exception as exc:  # noqa: BLE001 - any parse failure (a pickled array included) is corruption
        raise fail(STATES, f"does not hold a valid state sample ({type(exc).__name__}: {exc})") from exc
    if sample.obs_dim != obs_dim:
        raise fail(STATES, f"holds observations of size {sample.obs_dim}, the member's policy takes {obs_dim}")
    return sample
