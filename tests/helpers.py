"""Helpers shared by the test modules (pytest puts this folder on sys.path)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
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


def assert_same(a, b, where: str) -> None:
    """Equal values, dtypes and structure (infos included), bit for bit."""
    if isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), f"{where}: {type(a).__name__} of {len(a)}"
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), f"{where}: keys {list(a)} != {list(b)}"
        for key in a:
            assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape, \
            f"{where}: {a.dtype}{a.shape} != {getattr(b, 'dtype', type(b))}{getattr(b, 'shape', '')}"
        if a.dtype == object:
            for i, (x, y) in enumerate(zip(a, b)):
                assert_same(x, y, f"{where}[{i}]")
        else:
            assert a.tobytes() == b.tobytes(), f"{where}: values differ"
    elif isinstance(a, (float, np.floating)):  # every bit: 0.0 and -0.0 differ, NaNs compare
        assert type(a) is type(b) and np.asarray(a).tobytes() == np.asarray(b).tobytes(), f"{where}: {a!r} != {b!r}"
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


#: Tasks and settings the fast steps (``fast_locomotion``, ``fast_task``) are compared on, with the
#: scale of the random actions: defaults, truncations at the time limit, every task setting they read.
LOCOMOTION_CASES = [
    ("Hopper-v5", {}, 1.0),
    ("Hopper-v5", {}, 0.2),  # longer episodes: truncations at the time limit
    ("Walker2d-v5", {}, 1.0),
    ("HalfCheetah-v5", {"max_episode_steps": 300}, 1.0),
    ("Hopper-v5", {"terminate_when_unhealthy": False, "healthy_reward": 2.0, "ctrl_cost_weight": 0.01,
                   "exclude_current_positions_from_observation": False, "frame_skip": 3,
                   "max_episode_steps": 200}, 1.0),
    ("Walker2d-v5", {"max_episode_steps": 50, "reset_noise_scale": 0.1, "forward_reward_weight": 2.0,
                     "terminate_when_unhealthy": False}, 1.0),
    ("HalfCheetah-v5", {"exclude_current_positions_from_observation": False, "max_episode_steps": 100}, 1.5),
    # ranges that are crossed: Hopper's healthy state (every joint and velocity), height and angle
    ("Hopper-v5", {"healthy_state_range": (-2.0, 2.0), "healthy_z_range": (0.9, 2.0),
                   "healthy_angle_range": (-0.15, 0.15)}, 0.5),
    ("Walker2d-v5", {"healthy_z_range": (0.95, 1.8), "healthy_angle_range": (-0.5, 0.5)}, 0.5),
]


def load_script(path: Path) -> ModuleType:
    """A script (``benchmarks/*.py``, ``scripts/*.py``) imported as a module, named after its file."""
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # a dataclass looks its module up while the module loads
    try:
        spec.loader.exec_module(module)
    finally:
        del sys.modules[spec.name]
    return module
