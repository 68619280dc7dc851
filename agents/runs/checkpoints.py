"""The resumable state of the member in training, and its saved evaluation."""

from __future__ import annotations

import dataclasses
import io
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ipd_zoo.peers import FrozenMLP

from ..learn.ppo import PPO
from ..evaluation.rollouts import Evaluation
from .run_dir import RunDirectoryError, write_file

__all__ = [
    "MemberState",
    "checkpoint_bytes",
    "save_checkpoint",
    "load_checkpoint",
    "checkpoint_value_heads",
    "save_evaluation",
    "load_visited_states",
]


@dataclass
class MemberState:
    """What a member's training carries besides PPO: the selection's state, episode counts, time spent."""

    selection: dict[str, Any] | None = None
    """:meth:`~agents.training.selection.BestIteration.state`"""
    episodes: int = 0
    """training episodes finished so far"""
    early_episodes: float = 0.0
    """of which the constraint ended"""
    would_be_episodes: float = 0.0
    """of which the constraint's rule fired (would have ended them, had it been enforced)"""
    wall_time_s: float = 0.0
    """time in PPO's iterations (collection and update)"""
    selection_time_s: float = 0.0
    """time in the checkpoint rule (``--select eval``'s deterministic episodes; ~0 otherwise)"""
    official_selection: dict[str, Any] | None = None
    """under ``--select eval``, the state of the official rule (``best``) kept beside it, so
    ``--compare-selections`` can evaluate its pick; ``None`` in a checkpoint from before it was kept"""

    def count(self, metrics: dict[str, Any]) -> None:
        """Add an iteration's finished episodes (for the early ratio over the whole training)."""
        n = int(metrics["episodes"])
        if n:
            self.episodes += n
            self.early_episodes += n * float(metrics["early_ratio"])
            self.would_be_episodes += n * float(metrics["would_be_early_ratio"])

    @property
    def early_ratio_training(self) -> float | None:
        return self.early_episodes / self.episodes if self.episodes else None

    @property
    def would_be_early_ratio_training(self) -> float | None:
        """The share of training episodes the constraint would have ended (a member resumed
        from an older checkpoint counts none before it)."""
        return self.would_be_episodes / self.episodes if self.episodes else None


def checkpoint_bytes(ppo: PPO, state: MemberState) -> bytes:
    """PPO's state and the member's bookkeeping as a checkpoint file's content (nothing written).

    Taken between iterations, it is a consistent snapshot: the run keeps the latest one to write
    when interrupted mid-iteration, when the live state is half updated.

    :param ppo: the learner.
    :param state: best iteration and wall-clock so far.
    """
    buf = io.BytesIO()
    # Shallow on purpose: dataclasses.asdict would turn the frozen best policy (a dataclass) into a dict.
    fields = {f.name: getattr(state, f.name) for f in dataclasses.fields(state)}
    torch.save({"ppo": ppo.state_dict(), **fields}, buf)
    return buf.getvalue()


def save_checkpoint(path: Path, ppo: PPO, state: MemberState) -> None:
    """Write PPO's state and the member's bookkeeping atomically.

    :param path: the checkpoint file.
    :param ppo: the learner.
    :param state: best iteration and wall-clock so far.
    :raises RunWriteError: the write failed (a full disk); the previous checkpoint is kept.
    """
    write_file(path, checkpoint_bytes(ppo, state))


def load_checkpoint(path: Path, ppo: PPO) -> MemberState:
    """Restore ``ppo`` from ``path`` if it exists; return the bookkeeping (fresh when there is none).

    :param path: the checkpoint file.
    :param ppo: the learner, restored in place.
    """
    if not path.exists():
        return MemberState()
    saved = torch.load(path, weights_only=False)  # our own file: it holds the frozen best policy
    ppo.load_state_dict(saved["ppo"])
    if "best" in saved:  # written before the selection window: its best, no window history
        saved["selection"] = {"best": saved.pop("best"), "recent": []}
    fields = {f.name for f in dataclasses.fields(MemberState)}
    state = MemberState(**{k: v for k, v in saved.items() if k in fields})
    _repair_best_policy(state)
    return state


def checkpoint_value_heads(path: Path) -> int | None:
    """The value heads of the learner saved at ``path`` (``None``: no checkpoint there).

    :param path: the checkpoint file.
    """
    if not path.exists():
        return None
    agent = torch.load(path, weights_only=False)["ppo"]["agent"]
    # The critic's last linear layer has one output per value head.
    weights = [k for k in agent if k.startswith("critic.") and k.endswith(".weight")]
    last = max(weights, key=lambda k: int(k.split(".")[1]))
    return int(agent[last].shape[0])


def _repair_best_policy(state: MemberState) -> None:
    """Checkpoints written on 2026-12-13 between the selection window and its fix hold the best
    policy as the dict of its fields (``dataclasses.asdict`` went too deep): rebuild it."""
    best = (state.selection or {}).get("best")
    if best is not None and isinstance(best.get("policy"), dict):
        init = {f.name for f in dataclasses.fields(FrozenMLP) if f.init}
        best["policy"] = FrozenMLP(**{k: v for k, v in best["policy"].items() if k in init})


def save_evaluation(path: Path, evaluation: Evaluation) -> None:
    """Write the evaluation's returns, lengths and visited states as ``.npz``, atomically.

    :param path: the file.
    :param evaluation: from :func:`~agents.evaluation.rollouts.evaluate_policy`.
    :raises RunWriteError: the write failed; the previous file is kept.
    """
    buf = io.BytesIO()
    np.savez(buf, returns=evaluation.returns, lengths=evaluation.lengths, states=evaluation.states)
    write_file(path, buf.getvalue())


def load_visited_states(path: Path) -> np.ndarray | None:
    """The states saved by :func:`save_evaluation`, or ``None`` if there is no such file.

    Read without pickle (the file is plain arrays: an object array in it is refused).

    :param path: the file.
    :raises RunDirectoryError: the file is truncated, not an ``.npz`` of arrays, or has no 2-D
        numeric ``states``; the message names it.
    """
    if not path.exists():
        return None
    try:
        saved = np.load(path, allow_pickle=False)
        if not isinstance(saved, np.lib.npyio.NpzFile):  # a bare .npy
            raise ValueError("not an .npz archive")
        with saved:
            states = np.asarray(saved["states"])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise RunDirectoryError(f"{path} is unreadable ({type(exc).__name__}: {' '.join(str(exc).split())})") from None
    if states.ndim != 2 or not np.issubdtype(states.dtype, np.number):
        raise RunDirectoryError(f"{path} is malformed: 'states' has shape {states.shape} and dtype {states.dtype}, "
                                "expected a 2-D array of numbers")
    return states
