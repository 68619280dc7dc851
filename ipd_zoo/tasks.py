"""Building the task every view wraps: a Gymnasium id or a zero-argument factory.

It sits below :mod:`ipd_zoo.peers` and :mod:`ipd_zoo.envs` (it imports neither), so
:func:`~ipd_zoo.peers.check_peer` can build a task without importing the views.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

__all__ = ["make_task", "reraise_interrupt"]


def reraise_interrupt(exc: BaseException) -> None:
    """Raise the ``KeyboardInterrupt`` (or subclass) that caused ``exc``, if one did; else return.

    A Ctrl-C that lands while a compiled module initialises (MuJoCo's bindings, on the first
    ``gymnasium.make`` of a task) comes back as an ``ImportError`` and then as Gymnasium's
    "MuJoCo is not installed": a user who pressed Ctrl-C would be told to install MuJoCo.
    """
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            raise exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__


def make_task(task: Any, render_mode: str | None = None, **task_kwargs: Any) -> gym.Env:
    """Build the task from a Gymnasium id or a zero-argument factory.

    :param task: a Gymnasium id (``"Hopper-v5"``) or a zero-argument factory of a ``gym.Env``.
    :param render_mode: passed to ``gymnasium.make`` (ids only).
    :param task_kwargs: passed to ``gymnasium.make`` (ids only; a factory takes its own).
    :raises ValueError: an id Gymnasium cannot make, or ``task_kwargs`` with a factory.
    :raises TypeError: a factory that returns no ``gym.Env``, or a ``task`` of another type.
    """
    if isinstance(task, str):
        try:
            return gym.make(task, render_mode=render_mode, **task_kwargs)
        except gym.error.Error as exc:
            reraise_interrupt(exc)
            raise ValueError(f"cannot make task {task!r}: {exc}") from exc
    if callable(task):
        if task_kwargs:
            raise ValueError("task_kwargs are only used with a Gymnasium id; pass them to your factory instead")
        made = task()
        if not isinstance(made, gym.Env):
            raise TypeError(f"the task factory returned {type(made).__name__}, not a gymnasium.Env")
        return made
    raise TypeError(f"task must be a Gymnasium id or a zero-argument factory, got {type(task).__name__}")
