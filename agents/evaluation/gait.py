"""Gait descriptors from the simulator: what a locomotion policy does with its body.

Two policies can be far apart in action space and still hop alike. These descriptors read the
physics directly, as quality-diversity locomotion benchmarks do with foot contacts:

============================ ================================================================
``contact_<foot>``           fraction of steps that foot touches the floor (MuJoCo contacts)
``torso_height``             mean height of the torso's root (``qpos[1]``, metres)
``torso_pitch``              mean pitch of the torso (``qpos[2]``, radians; + leans back)
``forward_velocity``         mean forward velocity of the root (``qvel[0]``, m/s)
``stride_frequency``         dominant frequency of the first foot's contact signal (Hz): the
                             largest non-zero-frequency peak of its spectrum; 0 when the foot
                             never changes contact (always up, always down)
============================ ================================================================

The root's x, z and pitch are the first three generalised coordinates of the planar MuJoCo
walkers (Hopper, Walker2d, HalfCheetah); :data:`FEET` names each task's foot geoms.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import gymnasium as gym
import mujoco
import numpy as np

__all__ = ["FEET", "GaitTrace", "feet_of", "descriptors", "gait_descriptors", "descriptor_names"]

#: The foot geoms of each task family, in the order their contact descriptors are listed.
FEET: dict[str, tuple[str, ...]] = {
    "Hopper": ("foot_geom",),
    "Walker2d": ("foot_geom", "foot_left_geom"),
    "HalfCheetah": ("bfoot", "ffoot"),
}
#: Episodes shorter than this many steps give no stride frequency (too short for a spectrum).
MIN_SPECTRUM_STEPS = 32


def feet_of(task: str) -> tuple[str, ...]:
    """The foot geoms of ``task`` (e.g. ``"Hopper-v5"``); a clear error for a task without a table."""
    family = task.split("/")[-1].split("-v")[0]
    if family not in FEET:
        raise ValueError(f"no gait descriptors for {task!r}: foot geoms are known for {sorted(FEET)}")
    return FEET[family]


def descriptor_names(task: str) -> tuple[str, ...]:
    """The descriptor keys of ``task``, in the order :func:`descriptors` returns them."""
    contacts = tuple(f"contact_{foot}" for foot in feet_of(task))
    return contacts + ("torso_height", "torso_pitch", "forward_velocity", "stride_frequency")


@dataclass
class GaitTrace:
    """What one episode's body did, step by step (filled by :meth:`record`)."""

    feet: tuple[str, ...]
    dt: float  #: seconds per environment step
    contacts: list[np.ndarray] = field(default_factory=list)  #: per step, ``(len(feet),)`` bool
    height: list[float] = field(default_factory=list)
    pitch: list[float] = field(default_factory=list)
    x_velocity: list[float] = field(default_factory=list)

    def record(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Append the current simulator state (call after each step)."""
        floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f) for f in self.feet]
        touching = np.zeros(len(ids), dtype=bool)
        for k in range(data.ncon):
            pair = (int(data.contact[k].geom1), int(data.contact[k].geom2))
            if floor in pair:
                other = pair[1] if pair[0] == floor else pair[0]
                touching |= np.array([other == i for i in ids])
        self.contacts.append(touching)
        self.height.append(float(data.qpos[1]))
        self.pitch.append(float(data.qpos[2]))
        self.x_velocity.append(float(data.qvel[0]))

    def __len__(self) -> int:
        return len(self.height)


def _dominant_frequency(signal: np.ndarray, dt: float) -> float:
    x = np.asarray(signal, dtype=np.float64)
    x = x - x.mean()
    if len(x) < MIN_SPECTRUM_STEPS:
        return float("nan")
    if not np.any(x):
        return 0.0
    power = np.abs(np.fft.rfft(x)) ** 2
    freqs = np.fft.rfftfreq(len(x), d=dt)
    return float(freqs[1:][np.argmax(power[1:])])


def descriptors(traces: list[GaitTrace]) -> dict[str, float]:
    """The descriptors of one or more episodes (means over all their steps; the stride frequency
    is the step-weighted mean over the episodes long enough for a spectrum)."""
    traces = [t for t in traces if len(t)]
    if not traces:
        raise ValueError("descriptors needs at least one recorded step")
    feet = traces[0].feet
    contacts = np.concatenate([np.asarray(t.contacts, dtype=float).reshape(-1, len(feet)) for t in traces])
    out = {f"contact_{foot}": float(contacts[:, i].mean()) for i, foot in enumerate(feet)}
    out["torso_height"] = float(np.mean(np.concatenate([t.height for t in traces])))
    out["torso_pitch"] = float(np.mean(np.concatenate([t.pitch for t in traces])))
    out["forward_velocity"] = float(np.mean(np.concatenate([t.x_velocity for t in traces])))
    freqs = [(len(t), _dominant_frequency(np.asarray(t.contacts, dtype=float)[:, 0], t.dt)) for t in traces]
    usable = [(n, f) for n, f in freqs if np.isfinite(f)]
    out["stride_frequency"] = (
        float(sum(n * f for n, f in usable) / sum(n for n, _ in usable)) if usable else float("nan")
    )
    return out


def gait_descriptors(
    policy: Callable[[np.ndarray], np.ndarray],
    task: str,
    episodes: int = 5,
    seed: int = 0,
) -> dict[str, float]:
    """Run ``episodes`` deterministic episodes of ``policy`` on ``task`` and describe the gait.

    :param policy: maps a batch of raw observations ``(1, obs_dim)`` to actions (a FrozenMLP).
    :param task: a Gymnasium MuJoCo walker with an entry in :data:`FEET`.
    :param episodes: episodes, seeded ``seed, seed + 1, ...``.
    :param seed: the first episode's seed.
    """
    feet = feet_of(task)
    env = gym.make(task)
    try:
        sim = env.unwrapped
        low, high = env.action_space.low, env.action_space.high
        traces = []
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            trace = GaitTrace(feet, float(sim.dt))
            done = False
            while not done:
                action = np.clip(np.asarray(policy(obs[None]), dtype=np.float64).reshape(-1), low, high)
                obs, _, terminated, truncated, _ = env.step(action)
                trace.record(sim.model, sim.data)
                done = terminated or truncated
            traces.append(trace)
    finally:
        env.close()
    return descriptors(traces)
