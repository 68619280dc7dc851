"""Building the task every view wraps: a Gymnasium id or a zero-argument factory."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["make_task", "probe_step_info"]


def make_task(task: Any, render_mode: str | None = None, **task_kwargs: Any) -> gym.Env:
    """Build the task from a Gymnasium id or a zero-argument factory."""
    if isinstance(task, str):
        try:
            return gym.make(task, render_mode=render_mode, **task_kwargs)
        except gym.error.Error as exc:
            raise ValueError(f"cannot make task {task!r}: {exc}") from exc
    if callable(task):
        if task_kwargs:
            raise ValueError("task_kwargs are only used with a Gymnasium id; pass them to your factory instead")
        made = task()
        if not isinstance(made, gym.Env):
            raise TypeError(f"the task factory returned {type(made).__name__}, not a gymnasium.Env")
        return made
    raise TypeError(f"task must be a Gymnasium id or a zero-argument factory, got {type(task).__name__}")


def probe_step_info(task: gym.Env) -> tuple[dict[str, Any], tuple[str, ...]]:
    """The keys (and example values) of ``task.step``'s info, and the keys whose type follows
    the action's dtype, from throw-away steps.

    Views fill the step-only keys at reset so reset and step infos have the same keys. Some
    values are computed from the action (Hopper's ``reward_ctrl`` is float32 for a float32
    action, float64 for a float64 one): probing with both dtypes finds them, and the views
    give those keys as float64 at reset and at every step. The probe reseeds nothing the
    caller relies on: every view resets the task before use.

    :returns: ``(example info, keys to give as float64)``.
    """
    space = task.action_space
    if not isinstance(space, gym.spaces.Box):
        info = _probe(task, space.sample())
        return info, ()
    low = np.where(np.isfinite(space.low), space.low, -1.0)
    high = np.where(np.isfinite(space.high), space.high, 1.0)
    middle = (low + high) / 2
    infos = [_probe(task, middle.astype(dtype)) for dtype in (space.dtype, np.float32, np.float64)]
    narrow = tuple(
        key
        for key in infos[0]
        if any(isinstance(info.get(key), np.floating) and type(info.get(key)) is not np.float64 for info in infos)
    )
    return infos[0], narrow


def _probe(task: gym.Env, action: Any) -> dict[str, Any]:
    try:
        task.reset()
        _, _, _, _, info = task.step(action)
    except Exception:  # a task that cannot be probed keeps its reset keys only
        return {}
    return dict(info)
