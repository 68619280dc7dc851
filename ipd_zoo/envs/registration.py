"""Gymnasium ids for the single-agent view: ``ipd_zoo/<task id>``.

``gymnasium.make("ipd_zoo/Hopper-v5", peers=..., threshold=...)`` is
:func:`~ipd_zoo.envs.learner.learner_env` on ``Hopper-v5``, so Gymnasium tooling (SB3's
``make_vec_env``, vector envs, wrappers) takes the peers along. Every Gymnasium id known when
ipd-zoo is imported gets one (``gymnasium.make("ipd_zoo:ipd_zoo/Hopper-v5", ...)`` imports it
for you); call :func:`register_learner_env` for a task registered later.
The task's own time limit applies inside, so these ids add none.

Without importing ipd-zoo, only the ``"ipd_zoo:"`` prefix works: Gymnasium 1.0 removed the
``gymnasium.envs`` plugin entry points that let an installed package register its ids at
``import gymnasium``, and ipd-zoo needs Gymnasium >= 1.1, so a ``[project.entry-points]``
table would never be read.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

__all__ = ["NAMESPACE", "register_learner_env", "register_all"]

NAMESPACE = "ipd_zoo"


def make_learner_env(task: str, **kwargs: Any):
    """Entry point of the ``ipd_zoo/...`` ids."""
    from .learner import learner_env

    return learner_env(task, **kwargs)


def register_learner_env(task_id: str) -> str:
    """Register ``ipd_zoo/<task_id>`` (idempotent); returns the new id."""
    new_id = f"{NAMESPACE}/{task_id}"
    if new_id not in gym.registry:
        gym.register(
            id=new_id,
            entry_point=f"{__name__}:make_learner_env",
            kwargs={"task": task_id},
            disable_env_checker=True,  # the task inside is checked by its own id; peers may be any callables
            order_enforce=False,
        )
    return new_id


def register_all() -> None:
    """Register ``ipd_zoo/<id>`` for every Gymnasium id known now that has no namespace of its own."""
    for task_id, spec in list(gym.registry.items()):
        if spec.namespace is None:
            register_learner_env(task_id)
