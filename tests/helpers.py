"""Helpers shared by the test modules (pytest puts this folder on sys.path)."""

from __future__ import annotations

from pathlib import Path

import pytest

from agents.training import PopulationConfig


def small_population_config(out: Path, **overrides) -> PopulationConfig:
    """A 2-member Hopper IPD run of a few thousand steps, quiet and checkpointed every iteration."""
    settings = dict(
        env="Hopper-v5",
        method="ipd",
        members=2,
        timesteps=2048,
        num_envs=4,
        num_steps=256,
        out=str(out),
        eval_episodes=2,
        checkpoint_every=1,
        progress=False,
        cores=1,  # pytest runs a worker per core; tests/test_critic_process.py covers --cores 2
        ppo={"num_minibatches": 4, "update_epochs": 2},
    )
    settings.update(overrides)
    return PopulationConfig(**settings)


def gl_works() -> bool:
    """Whether MuJoCo can draw off-screen here (picks an EGL or OSMesa backend if none is set)."""
    from agents.reporting import rendering

    try:
        rendering.check_gl()
    except rendering.RenderError:
        return False
    return True


#: Skips a test that films members where there is no off-screen GL (see scripts/setup.sh).
needs_gl = pytest.mark.skipif(not gl_works(), reason="no off-screen GL here (see scripts/setup.sh)")
