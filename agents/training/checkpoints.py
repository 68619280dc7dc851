"""The resumable state of the member in training, and its saved evaluation."""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ipd_zoo.store.atomic import atomic_write_bytes

from ..ppo import PPO
from ..reporting.evaluation import Evaluation

__all__ = ["MemberState", "save_checkpoint", "load_checkpoint", "save_evaluation", "load_visited_states"]


@dataclass
class MemberState:
    """What a member's training carries besides PPO: the best iteration so far, and time spent."""

    best: dict[str, Any] | None = None
    wall_time_s: float = 0.0


def save_checkpoint(path: Path, ppo: PPO, state: MemberState) -> None:
    """Write PPO's state and the member's bookkeeping atomically.

    :param path: the checkpoint file.
    :param ppo: the learner.
    :param state: best iteration and wall-clock so far.
    """
    buf = io.BytesIO()
    torch.save({"ppo": ppo.state_dict(), "best": state.best, "wall_time_s": state.wall_time_s}, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: Path, ppo: PPO) -> MemberState:
    """Restore ``ppo`` from ``path`` if it exists; return the bookkeeping (fresh when there is none).

    :param path: the checkpoint file.
    :param ppo: the learner, restored in place.
    """
    if not path.exists():
        return MemberState()
    saved = torch.load(path, weights_only=False)  # our own file: it holds the frozen best policy
    ppo.load_state_dict(saved["ppo"])
    return MemberState(saved["best"], saved["wall_time_s"])


def save_evaluation(path: Path, evaluation: Evaluation) -> None:
    """Write the evaluation's returns, lengths and visited states as ``.npz``, atomically.

    :param path: the file.
    :param evaluation: from :func:`~agents.reporting.evaluation.evaluate_policy`.
    """
    buf = io.BytesIO()
    np.savez(buf, returns=evaluation.returns, lengths=evaluation.lengths, states=evaluation.states)
    atomic_write_bytes(path, buf.getvalue())


def load_visited_states(path: Path) -> np.ndarray | None:
    """The states saved by :func:`save_evaluation`, or ``None`` if there is no such file.

    :param path: the file.
    """
    if not path.exists():
        return None
    with np.load(path) as saved:
        return saved["states"]
