"""What every ``*_learner.py`` example measures, whichever library ran the episodes.

Each example wraps its deterministic-action function in a :class:`MuRecorder` (the env calls it
once per step, on ``s_t``) and turns what its library handed back for every step into a
:class:`StepRecord`, in step order. :func:`summarize` then checks, without the library:

* every reported peer distance is the distance from the learner's deterministic action to
  that peer's reported action, and that action is the frozen peer's own on ``s_t``;
* a constraint (or task) termination reached the library as a termination, not as a
  truncation alone (both flags may be set when it falls on the time limit's step);
* a truncation is only ever the time limit: it falls on the episode's ``max_cycles``-th step.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Sequence, TypeVar

import numpy as np
import torch

__all__ = [
    "MuRecorder",
    "StepRecord",
    "InteropReport",
    "summarize",
    "torch_peer",
    "peer_actions",
    "one_torch_thread",
    "parse_example_args",
    "ExampleArgs",
]

A = TypeVar("A")

#: Help of the settings the examples share (each example's ``Args`` dataclass holds its own).
ARG_HELP = {
    "task": "Gymnasium id of the task",
    "peers_from": "population store whose members are the peers (default: random peers)",
    "timesteps": "env steps to train for",
    "seed": "seeds the peers, the learner and the env",
    "num_peers": "random frozen peers (at least 1: the example measures the distances to them)",
    "threshold": "r0 (0.6 on Hopper)",
    "start_step": "tS, steps before the constraint applies",
    "max_cycles": "episode limit (default: the task's)",
    "batch_size": "env steps per PPO iteration",
    "n_steps": "env steps per PPO update (above 1)",
}


@dataclass
class ExampleArgs:
    """The settings of the RLlib, TorchRL and Tianshou examples (``--timesteps`` etc.)."""

    task: str = "Hopper-v5"
    timesteps: int = 4000
    seed: int = 0
    num_peers: int = 2
    threshold: float = 0.6
    start_step: int = 20
    max_cycles: int | None = None
    batch_size: int = 1000


def parse_example_args(cls: type[A], description: str | None, argv: Sequence[str] | None = None) -> A:
    """An example's ``Args`` dataclass from the command line: one ``--flag`` per field.

    :param cls: the dataclass; its field defaults are the flags' defaults.
    :param description: shown by ``--help`` (the example's docstring).
    :param argv: arguments (default ``sys.argv[1:]``).
    """
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in dataclasses.fields(cls):
        kind = {"int": int, "float": float}.get(str(f.type).split(" ")[0])
        parser.add_argument(f"--{f.name.replace('_', '-')}", type=kind, default=f.default, help=ARG_HELP.get(f.name))
    ns = vars(parser.parse_args(argv))
    for name in ("timesteps", "batch_size", "num_peers"):
        if name in ns and ns[name] < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    if "n_steps" in ns and ns["n_steps"] < 2:
        parser.error("--n-steps must be above 1")
    return cls(**ns)


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """Run torch on one thread, then restore the setting.

    The examples evaluate small networks on one observation at a time, where extra threads
    only contend (with Ray's processes, with each other on a small machine).
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


class MuRecorder:
    """``fn(obs) -> deterministic action`` that remembers each call, in order.

    :param fn: the learner's deterministic policy on one observation ``(obs_dim,)``.
    """

    def __init__(self, fn: Callable[[np.ndarray], Any]):
        self.fn = fn
        self.observations: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        mu = np.asarray(self.fn(obs), dtype=np.float64)
        self.observations.append(np.array(obs, dtype=np.float64, copy=True))
        self.actions.append(mu.copy())
        return mu

    def clear(self) -> None:
        """Forget the calls so far (e.g. those of a library's own env check)."""
        self.observations.clear()
        self.actions.clear()


@dataclass
class StepRecord:
    """One env step as the library reported it.

    :param peer_distance: ``(M,)`` reported distances to the peers
    :param peer_action: ``(M, A)`` reported peer actions on ``s_t``
    :param terminated: the learner's termination flag as the library stored it
    :param truncated: the learner's truncation flag as the library stored it
    :param constraint_terminated: the env's ``constraint_terminated`` info for this step
    :param task_terminated: the env's ``task_terminated`` info for this step
    """

    peer_distance: np.ndarray
    peer_action: np.ndarray
    terminated: bool
    truncated: bool
    constraint_terminated: bool
    task_terminated: bool


@dataclass
class InteropReport:
    """What an example measured; every ``*_errors``/``bad_*`` figure should be 0."""

    library: str
    steps: int
    episodes: int
    constraint_terminations: int
    task_terminations: int
    truncations: int
    max_distance_error: float
    max_peer_action_error: float
    bad_terminations: int
    bad_truncations: int
    extra: dict[str, Any] = field(default_factory=dict)

    def lines(self) -> list[str]:
        """A few human-readable lines for the example to print."""
        out = [
            f"[{self.library}] {self.steps} steps, {self.episodes} episodes: "
            f"{self.constraint_terminations} ended by the uniqueness constraint, "
            f"{self.task_terminations} by the task, {self.truncations} truncated by the time limit",
            f"[{self.library}] max |reported distance - ||mu - peer action|||: {self.max_distance_error:.2e}; "
            f"max |reported peer action - frozen peer(s_t)|: {self.max_peer_action_error:.2e}",
            f"[{self.library}] terminations not seen as terminations: {self.bad_terminations}; "
            f"truncations before the time limit: {self.bad_truncations}",
        ]
        out += [f"[{self.library}] {k}: {v}" for k, v in self.extra.items()]
        return out


def torch_peer(obs_dim: int, act_dim: int, seed: int) -> torch.nn.Module:
    """A seeded random frozen peer: ``obs -> tanh(MLP(obs))``, the shape trained peers have."""
    gen = torch.Generator().manual_seed(seed)
    net = torch.nn.Sequential(
        torch.nn.Linear(obs_dim, 32), torch.nn.Tanh(), torch.nn.Linear(32, act_dim), torch.nn.Tanh()
    )
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(torch.empty_like(p).uniform_(-1.0, 1.0, generator=gen) / np.sqrt(p.shape[-1]))
    return net.double().requires_grad_(False)


def peer_actions(peers: Sequence[Any], observations: np.ndarray) -> np.ndarray:
    """``(T, M, A)`` the frozen peers' own actions on ``(T, obs_dim)`` observations.

    :param peers: torch modules or batched callables ``(B, obs) -> (B, act)``
    :param observations: the states the env showed them
    """
    obs = np.asarray(observations, dtype=np.float64)
    out = []
    for p in peers:
        if isinstance(p, torch.nn.Module):
            dtype = next(p.parameters()).dtype
            with torch.no_grad():
                out.append(p(torch.as_tensor(obs, dtype=dtype)).double().numpy())
        else:
            out.append(np.asarray(p(obs), dtype=np.float64))
    return np.stack(out, axis=1)


def summarize(
    library: str,
    recorder: MuRecorder,
    records: Sequence[StepRecord],
    peers: Sequence[Any],
    *,
    max_cycles: int | None = None,
    metric: str = "l2",
) -> InteropReport:
    """Check ``records`` (one per env step, in order) against the recorded deterministic actions.

    :param library: name to print
    :param recorder: the learner policy the env called, one call per step
    :param records: what the library reported for each step
    :param peers: the frozen peers the env holds (to recompute their actions on ``s_t``)
    :param max_cycles: the env's episode limit; ``None``: the task's own (then any
        truncation counts as a time limit)
    :param metric: ``"l2"`` or ``"l1"``, the env's distance
    """
    if len(records) != len(recorder.actions):
        raise ValueError(
            f"{library}: {len(records)} reported steps but the learner policy was called "
            f"{len(recorder.actions)} times; one call per step is expected"
        )
    if not records:
        raise ValueError(f"{library}: no steps were reported")
    mu = np.stack(recorder.actions)  # (T, A)
    reported_action = np.stack([np.asarray(r.peer_action, dtype=np.float64) for r in records])  # (T, M, A)
    reported_distance = np.stack([np.asarray(r.peer_distance, dtype=np.float64) for r in records])  # (T, M)
    diff = reported_action - mu[:, None, :]
    distance = np.sqrt((diff**2).sum(-1)) if metric == "l2" else np.abs(diff).sum(-1)
    own = peer_actions(peers, np.stack(recorder.observations))
    constraint = np.array([r.constraint_terminated for r in records])
    task = np.array([r.task_terminated for r in records])
    terminated = np.array([r.terminated for r in records])
    truncated = np.array([r.truncated for r in records])
    ended = terminated | truncated
    # 1-based step of each record within its episode (records are consecutive steps)
    step_in_episode = np.empty(len(records), dtype=np.int64)
    t = 0
    for k, end in enumerate(ended):
        t += 1
        step_in_episode[k] = t
        t = 0 if end else t
    early_truncation = truncated & (step_in_episode != max_cycles) if max_cycles is not None else np.zeros_like(truncated)
    return InteropReport(
        library=library,
        steps=len(records),
        episodes=int(ended.sum()),
        constraint_terminations=int(constraint.sum()),
        task_terminations=int((task & ~constraint).sum()),
        truncations=int((truncated & ~terminated).sum()),
        max_distance_error=float(np.abs(distance - reported_distance).max()),
        max_peer_action_error=float(np.abs(own - reported_action).max()),
        bad_terminations=int(((constraint | task) & ~terminated).sum()),
        bad_truncations=int(early_truncation.sum()),
    )
