"""The run directory and its settings file.

===========================  ==================================================================
``population/``              the store (:class:`ipd_zoo.Population`): one frozen member each
``metrics.csv``              one row per PPO iteration of every member
``tensorboard/member_NNN``   TensorBoard logs
``checkpoints/``             resumable training state of the member in progress
``eval/member_NNN.npz``      the member's deterministic evaluation returns and visited states
``summary.json``             evaluation return and uniqueness figures of every member
``run_config.json``          the settings; a resumed run must use the same ones (except
                             :data:`RESUMABLE_CHANGES`: ``out``, so a moved directory resumes,
                             and ``members``, so a population can grow)
``auto_threshold.json``      r0 measured for ``--threshold auto``, reused on resume
``attempts/``                the attempts that missed ``--retry-below`` (:mod:`agents.runs.attempts`)
``.lock``                    the writer's ``flock`` (:class:`~agents.runs.locks.DirectoryLock`)
===========================  ==================================================================

Nothing is created until every setting has been checked (:meth:`RunDirectory.check_settings`
only reads), so a refused start leaves the directory as it was. Every file is written
atomically; a write that fails (a full disk) raises :class:`RunWriteError` naming the file,
whose previous content is kept.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Mapping

from ipd_zoo.fileio.atomic import TMP_PREFIX, atomic_write_bytes
from ipd_zoo.fileio.jsonio import dumps

__all__ = ["RunDirectory", "RunDirectoryError", "RunWriteError", "RESUMABLE_CHANGES", "write_file", "write_json",
           "STORE", "METRICS", "SUMMARY", "SETTINGS", "AUTO_THRESHOLD", "CHECKPOINTS", "EVALUATIONS", "TENSORBOARD",
           "ATTEMPTS", "attempt_name"]

# The one place the run directory's names are written down: everything else asks RunDirectory.
STORE = "population"
METRICS = "metrics.csv"
SUMMARY = "summary.json"
SETTINGS = "run_config.json"
AUTO_THRESHOLD = "auto_threshold.json"
CHECKPOINTS = "checkpoints"
EVALUATIONS = "eval"
TENSORBOARD = "tensorboard"
ATTEMPTS = "attempts"

#: Settings that may change between a run and its resumption without changing the members'
#: results: ``out`` (the directory may be moved), ``members`` (a population may grow; member
#: ``i`` trains the same whatever the total), ``compare_selections`` (only adds evaluations) and
#: ``cores`` (the same numbers on any count).
RESUMABLE_CHANGES = ("progress", "checkpoint_every", "vectorization", "cores", "out", "members", "compare_selections")
#: Settings compared through the one that resolves them, where both sides record it: the extra
#: PPO settings (``ppo``) are what ``ppo_resolved`` is built from, so the same PPO resumes however
#: it is spelt (a ``--ppo`` that names a default's value, say, after that default changed).
RESOLVED_BY = {"ppo": "ppo_resolved"}
#: Folders whose interrupted writes (``.tmp-*``) the run's writer removes at start.
_TMP_FOLDERS = (".", CHECKPOINTS, EVALUATIONS, ATTEMPTS)


def attempt_name(name: str, attempt: int) -> str:
    """What a member's attempt ``attempt`` (from 0) is filed under: the member's own name for the
    first (so runs without retries look as before), ``member_NNN.attempt<a>`` for the others."""
    return name if attempt == 0 else f"{name}.attempt{attempt}"


class RunDirectoryError(ValueError):
    """A file of the run directory is unreadable or malformed; the message names it."""


class RunWriteError(OSError):
    """Writing a file of the run directory failed (a full disk, say); its previous content is kept.

    :param path: the file.
    :param cause: the error the write raised.
    """

    def __init__(self, path: Path, cause: OSError):
        super().__init__(f"cannot write {path}: {cause.strerror or cause}")
        self.path, self.cause = Path(path), cause


class RunDirectory:
    """Paths of one run directory (see the module docstring).

    :param path: the directory (``--out``).
    """

    def __init__(self, path: Path | str):
        self.path = Path(path)
        self.settings = self.path / SETTINGS
        self.store = self.path / STORE
        self.metrics = self.path / METRICS
        self.summary = self.path / SUMMARY
        self.auto_threshold = self.path / AUTO_THRESHOLD

    def checkpoint(self, name: str) -> Path:
        """The member's resumable training state."""
        return self.path / CHECKPOINTS / f"{name}.pt"

    def evaluation(self, name: str) -> Path:
        """The member's deterministic evaluation (returns and visited states)."""
        return self.path / EVALUATIONS / f"{name}.npz"

    def tensorboard(self, name: str) -> Path:
        """The member's TensorBoard log folder."""
        return self.path / TENSORBOARD / name

    @property
    def attempts(self) -> Path:
        """The folder of the attempts that missed ``--retry-below``."""
        return self.path / ATTEMPTS

    def remove_temporaries(self) -> list[Path]:
        """Delete the ``.tmp-*`` files interrupted writes left behind; call only holding the lock.

        :returns: the files removed.
        """
        removed = []
        for folder in _TMP_FOLDERS:
            for tmp in sorted((self.path / folder).glob(f"{TMP_PREFIX}*")):
                if tmp.is_file():
                    tmp.unlink(missing_ok=True)
                    removed.append(tmp)
        return removed

    def check_settings(self, settings: Mapping[str, Any],
                       read_back: Callable[[Mapping[str, Any]], Mapping[str, Any]] = dict) -> None:
        """Raise ``ValueError`` if the directory holds a run with other settings. Reads only.

        :param settings: the settings of the run about to start or resume, as ``run_config.json``
            records them (``PopulationConfig.to_dict()``).
        :param read_back: the saved settings as this version reads them (older files completed:
            ``PopulationConfig.from_saved``).
        """
        if not self.settings.exists():
            return
        try:
            theirs = read_back(json.loads(self.settings.read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise RunDirectoryError(f"{self.settings} is corrupt ({exc}); remove it or use another --out") from None
        mine = _saved_form(settings)
        skip = set(RESUMABLE_CHANGES) | {k for k, by in RESOLVED_BY.items() if by in mine and by in theirs}
        differ = sorted(k for k in set(mine) | set(theirs) if k not in skip and mine.get(k) != theirs.get(k))
        if differ:
            detail = ", ".join(_difference(k, theirs.get(k), mine.get(k)) for k in differ)
            flags = _resume_flags(theirs, mine, differ)
            hint = "use another --out"
            if flags:
                hint = f"resume it with {' '.join(flags)}, or {hint}"
            raise ValueError(f"{self.path} holds a run with other settings ({detail}); {hint}")

    def create(self, settings: Mapping[str, Any]) -> None:
        """Make the directory and its subfolders and write the settings.

        :param settings: the run's settings (``PopulationConfig.to_dict()``), written to ``run_config.json``.
        """
        self.path.mkdir(parents=True, exist_ok=True)
        for sub in (CHECKPOINTS, EVALUATIONS, TENSORBOARD):
            (self.path / sub).mkdir(exist_ok=True)
        write_json(self.settings, dict(settings))


def write_file(path: Path, data: bytes) -> None:
    """Write ``data`` atomically; a failed write raises :class:`RunWriteError` and keeps the old file.

    :param path: the file.
    :param data: its new content.
    """
    try:
        atomic_write_bytes(path, data)
    except OSError as exc:
        raise RunWriteError(path, exc) from exc


def write_json(path: Path, value: Any) -> None:
    """Write ``value`` as strict JSON, atomically (:func:`write_file`).

    :param path: the file.
    :param value: anything :func:`ipd_zoo.fileio.jsonio.to_jsonable` accepts.
    """
    write_file(path, dumps(value, path.name))


def _difference(key: str, theirs: Any, mine: Any) -> str:
    """``key: old -> new``; for two mappings, only the entries that differ (``ppo_resolved.gamma: ...``)."""
    if isinstance(theirs, dict) and isinstance(mine, dict):
        keys = sorted(k for k in set(theirs) | set(mine) if theirs.get(k) != mine.get(k))
        return ", ".join(f"{key}.{k}: {theirs.get(k)!r} -> {mine.get(k)!r}" for k in keys)
    return f"{key}: {theirs!r} -> {mine!r}"


def _is_word(value: Any) -> bool:
    return isinstance(value, (str, int, float)) and not isinstance(value, bool)


def _is_sizes(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, int) and not isinstance(v, bool) for v in value)


def _resume_flags(theirs: Mapping[str, Any], mine: Mapping[str, Any], differ: list[str]) -> list[str] | None:
    """The flags that give the saved values back, when every difference has one (``None`` otherwise).

    A setting whose default changed since the run began is the usual cause. A one-word value is
    ``--name value``, layer sizes ``--name 64,64`` (a method's settings have flags of their own); the PPO settings
    (``ppo_resolved``, any JSON value) go back through one ``--ppo`` object, the run's own extra
    settings included.
    """
    flags, ppo = [], {}
    for key in differ:
        old, new = theirs.get(key), mine.get(key)
        if isinstance(old, dict) and isinstance(new, dict):
            if set(old) != set(new):
                return None
            changed = {k: old[k] for k in old if old[k] != new[k]}
            if key == "ppo_resolved":
                ppo.update(changed)
            elif key == "method_settings" and all(map(_is_word, changed.values())):  # flags of their own
                flags += [f"--{k.replace('_', '-')} {v}" for k, v in changed.items()]
            else:
                return None
        elif _is_word(old):
            flags.append(f"--{key.replace('_', '-')} {old}")
        elif _is_sizes(old):  # layer sizes, typed as 64,64
            flags.append(f"--{key.replace('_', '-')} {','.join(map(str, old))}")
        else:
            return None
    if ppo:
        flags.append("--ppo '" + json.dumps({**(theirs.get("ppo") or {}), **ppo}, separators=(", ", ": "))
                     + "' (in place of any other PPO flags)")
    return flags


def _saved_form(settings: Mapping[str, Any]) -> dict[str, Any]:
    """The settings as they read back from ``run_config.json``."""
    return json.loads(dumps(dict(settings)))
