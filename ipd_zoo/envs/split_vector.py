"""A vector env whose copies are split over processes, each process stepping its share in turn.

Gymnasium's ``AsyncVectorEnv`` runs one process per copy; for MuJoCo locomotion (~50-100 us a
step) the messages cost more than the physics. :class:`SplitVectorEnv` instead gives each of
``W`` processes a contiguous share of the copies as a ``SyncVectorEnv``: the main process steps
the first share itself while the workers step theirs, so one message pair per worker and step
buys ``K / W`` physics steps of parallel work. Results are identical to ``SyncVectorEnv`` with
the same seeds.
"""

from __future__ import annotations

import multiprocessing as mp
import time
import traceback
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from .fast_locomotion import sync_vector_env

__all__ = ["SplitVectorEnv"]


#: How long a waiting side polls before it blocks. Waking a blocked process costs ~100 us on a
#: VM, as much as a MuJoCo step; during a rollout the next message comes well within this.
SPIN_SECONDS = 0.002


def _wait(conn) -> None:
    """Poll ``conn`` for up to SPIN_SECONDS, then block until a message arrives."""
    deadline = time.perf_counter() + SPIN_SECONDS
    while not conn.poll():
        if time.perf_counter() > deadline:
            conn.poll(None)
            return


def _worker(conn, env_fns: Sequence[Callable[[], gym.Env]], fast_step: bool) -> None:
    envs = None
    try:
        envs = sync_vector_env(env_fns, fast_step)
        conn.send(("ok", None))
        while True:
            _wait(conn)
            command, data = conn.recv()
            if command == "step":
                conn.send(("ok", envs.step(data)))
            elif command == "reset":
                conn.send(("ok", envs.reset(**data)))
            elif command == "close":
                break
    except (KeyboardInterrupt, EOFError):
        pass
    except Exception:  # report to the main process instead of dying silently
        try:
            conn.send(("error", traceback.format_exc()))
        except (BrokenPipeError, OSError):
            pass
    finally:
        if envs is not None:
            envs.close()
        conn.close()


def _merge_infos(parts: Sequence[dict], sizes: Sequence[int]) -> dict:
    """Concatenate Gymnasium vector-env info dicts of consecutive shares of the copies."""
    keys: list[str] = []
    for part in parts:
        keys += [k for k in part if k not in keys]
    merged: dict[str, Any] = {}
    for key in keys:
        present = [part.get(key) for part in parts]
        if any(isinstance(v, dict) for v in present):
            merged[key] = _merge_infos([v if isinstance(v, dict) else {} for v in present], sizes)
            continue
        template = next(v for v in present if v is not None)
        pieces = []
        for value, size in zip(present, sizes):
            if value is None:  # this share had no such info: fill, masked out by "_key"
                value = np.zeros((size, *template.shape[1:]), dtype=template.dtype)
                if template.dtype == object:
                    value[:] = None
            pieces.append(value)
        merged[key] = np.concatenate(pieces)
    return merged


class SplitVectorEnv(gym.vector.VectorEnv):
    """``len(env_fns)`` copies of a task over ``workers`` processes (``SAME_STEP`` autoreset).

    :param env_fns: picklable zero-argument factories, one per copy.
    :param workers: number of processes, the main one included (2 for a 2-core machine).
    :param context: multiprocessing start method (``None``: the platform's default, ``fork`` on
        Linux, which needs no ``if __name__ == "__main__"`` guard; workers never touch torch).
    :param fast_step: each share steps as a :class:`~ipd_zoo.envs.fast_locomotion.FastSyncVectorEnv`
        (the fast path where it is exact); ``False``: as a ``SyncVectorEnv``.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], workers: int = 2, context: str | None = None,
                 fast_step: bool = True):
        num_envs = len(env_fns)
        if workers < 1 or workers > num_envs:
            raise ValueError(f"workers must be between 1 and the number of copies ({num_envs}), got {workers}")
        bounds = np.linspace(0, num_envs, workers + 1).round().astype(int)
        self.sizes = [int(b - a) for a, b in zip(bounds[:-1], bounds[1:])]
        self.local = sync_vector_env(env_fns[: self.sizes[0]], fast_step)
        ctx = mp.get_context(context)
        self._conns = []
        self._procs = []
        for a, b in zip(bounds[1:-1], bounds[2:]):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, list(env_fns[a:b]), fast_step), daemon=True)
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        for conn in self._conns:
            self._receive(conn)
        self.num_envs = num_envs
        self.single_observation_space = self.local.single_observation_space
        self.single_action_space = self.local.single_action_space
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.metadata = dict(self.local.metadata)
        self.metadata["autoreset_mode"] = AutoresetMode.SAME_STEP
        self._offsets = bounds
        self._closed = False

    @staticmethod
    def _receive(conn) -> Any:
        try:
            _wait(conn)
            status, payload = conn.recv()
        except EOFError:
            raise RuntimeError("a SplitVectorEnv worker exited unexpectedly") from None
        if status == "error":
            raise RuntimeError(f"a SplitVectorEnv worker failed:\n{payload}")
        return payload

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: dict | None = None):
        if seed is None:
            seeds: list = [None] * self.num_envs
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(self.num_envs)]  # as SyncVectorEnv does
        else:
            seeds = list(seed)
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        shares: dict[int, dict] = {}
        for w in range(len(self.sizes)):
            a, b = self._offsets[w], self._offsets[w + 1]
            share_options = dict(options)
            if mask is not None:
                if not mask[a:b].any():
                    continue  # Gymnasium refuses an all-False mask: this share keeps its episodes
                share_options["reset_mask"] = mask[a:b]
            shares[w] = {"seed": seeds[a:b], "options": share_options}
        for w, kwargs in shares.items():
            if w:
                self._conns[w - 1].send(("reset", kwargs))
        results = {}
        if 0 in shares:
            results[0] = self.local.reset(**shares[0])
        for w in shares:
            if w:
                results[w] = self._receive(self._conns[w - 1])
        return self._gather(results)

    def _gather(self, results: dict[int, tuple]):
        """Observations of every copy (unchanged ones kept) and the merged infos."""
        obs = []
        infos, sizes = [], []
        for w, size in enumerate(self.sizes):
            if w in results:
                part_obs, part_info = results[w][0], results[w][-1]
            else:  # not reset: keep what that share last returned
                part_obs, part_info = self._last_obs[w], {}
            obs.append(part_obs)
            infos.append(part_info)
            sizes.append(size)
        self._last_obs = obs
        return np.concatenate(obs), _merge_infos(infos, sizes)

    def step(self, actions: np.ndarray):
        actions = np.asarray(actions)
        for w, conn in enumerate(self._conns, start=1):
            conn.send(("step", actions[self._offsets[w] : self._offsets[w + 1]]))
        parts = [self.local.step(actions[: self.sizes[0]])]
        parts += [self._receive(conn) for conn in self._conns]
        self._last_obs = [p[0] for p in parts]
        obs = np.concatenate(self._last_obs)
        rewards = np.concatenate([p[1] for p in parts])
        terminated = np.concatenate([p[2] for p in parts])
        truncated = np.concatenate([p[3] for p in parts])
        return obs, rewards, terminated, truncated, _merge_infos([p[4] for p in parts], self.sizes)

    def close_extras(self, **kwargs: Any) -> None:
        if self._closed:
            return
        self._closed = True
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
        self.local.close()
