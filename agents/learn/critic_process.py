"""The critic's half of PPO's minibatch steps, on a second process.

A minibatch step's two networks only meet at the gradient clip: the actor's loss, forward and
backward pass never touch the critic's, and the other way round. With a second free core the
critic's half can therefore run beside the actor's. Python threads cannot do it (each of the
step's ~40 small numpy calls hands the interpreter's lock over, which costs more than the call),
so :class:`CriticProcess` forks a process that shares, through anonymous shared memory
(:func:`shared_zeros`), the flat parameter, gradient and Adam vectors and the epoch's shuffled
observations, returns and old values. Per minibatch:

1. the main process names the minibatch; both processes run their network's forward pass, loss
   and backward pass, each writing its part of the one gradient vector;
2. the main process waits for the critic's part, computes the norm of the *whole* vector as the
   serial step does, and publishes the clip scale;
3. each process scales its part and takes Adam's step on it.

Every operation is the serial step's, on the same numbers (Adam and the scaling are elementwise;
the norm is one dot product over the whole vector, as before), so training is the same bit for
bit with and without the second process (``tests/test_critic_process.py`` compares whole runs).

The processes wait on each other by spinning on shared counters: a wake-up through the kernel
costs ~100 us on these VMs, longer than half a minibatch step. A wait longer than ~150 us
yields the core at each spin, in case the other process needs it (cores shared with other work). Between updates (while the main
process samples) the critic process blocks on a pipe instead, so that it leaves the core to
the physics threads. It is used only on Linux on x86-64, whose memory model keeps the order of
the plain stores the handshake relies on; elsewhere PPO steps serially (:func:`supported`).
"""

from __future__ import annotations

import ctypes
import math
import mmap
import os
import platform
import signal
import sys
import threading
import time
import traceback
import warnings
import weakref
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

from .ppo_loss import value_gradient, value_loss

if TYPE_CHECKING:
    from .actor_critic import ActorCritic
    from .adam import FlatAdam

__all__ = ["CriticProcess", "CriticProcessError", "shared_zeros", "supported"]

# The shared control block: int64 slots, then float64 slots.
_GO, _START, _READY, _SCALED, _DONE, _STEP, _CLIP_VLOSS, _SIZE = range(8)
_INTS = 8
_SCALE, _CLIP, _VF_COEF, _LR = range(4)
_VALUE_LOSS = 4  # one float per value head from here
_END = -1  # a _START that ends the update
_LIVENESS_S = 0.05  # seconds between checks, while waiting, that the other process still lives
_YIELD_AFTER = 2000  # spins (~150 us) after which a waiter yields its core at each spin: on cores shared
#                      with other work the process waited for may need this one
_REAP_S = 2.0  # seconds a closed critic process gets to exit before it is killed


class CriticProcessError(RuntimeError):
    """The critic process died or failed; the training cannot go on."""


def supported() -> bool:
    """Whether this platform can run the critic process (Linux on x86-64, with ``os.fork``)."""
    return sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64") and hasattr(os, "fork")


def shared_zeros(size: int, dtype: type = np.float32) -> np.ndarray:
    """A zeroed vector in anonymous shared memory: a process forked after it sees the same numbers."""
    itemsize = np.dtype(dtype).itemsize
    buffer = mmap.mmap(-1, max(size * itemsize, 1))  # MAP_SHARED | MAP_ANONYMOUS; kept alive by the array
    return np.frombuffer(buffer, dtype=dtype, count=size)


class CriticProcess:
    """The critic's half of every minibatch step on a forked process (see the module's text).

    Build the agent and the optimiser on :func:`shared_zeros` first, then this. The main process
    calls :meth:`begin` once per update, :meth:`gather` once per epoch, then per minibatch
    :meth:`start` (before its own half), :meth:`gradient_scale` (after it: the clip scale of the
    whole gradient) and :meth:`finish`-es the update, which waits until the critic's parameters
    are final. :meth:`close` ends the process (it also ends with its owner, or if the main
    process dies).

    :param agent: the actor-critic, its flat vectors in shared memory.
    :param optimizer: Adam over them, its moments in shared memory.
    :param batch_size: samples per update (the epoch buffers' length).
    :param max_grad_norm: the clip's norm.
    """

    def __init__(self, agent: "ActorCritic", optimizer: "FlatAdam", batch_size: int, max_grad_norm: float):
        for name, vector in (("parameters", agent.flat.values), ("gradients", agent.flat.grads),
                             ("Adam's first moments", optimizer.exp_avg), ("Adam's second moments", optimizer.exp_avg_sq),
                             ("Adam's buffer", optimizer._buffer)):
            if not _in_shared_memory(vector):
                raise ValueError(f"the {name} are not in shared memory: build the agent and the optimiser with "
                                 "allocate=shared_zeros before the critic process")
        self.agent, self.optimizer = agent, optimizer
        self.critic_part = agent.critic_slice()
        size = agent.flat.size
        self.actor_parts: Sequence[slice] = [p for p in (slice(0, self.critic_part.start), slice(self.critic_part.stop, size))
                                             if p.stop > p.start]
        self.max_grad_norm = max_grad_norm
        obs_dim = agent.critic_np.layers[0].weight.shape[1]
        self.num_values = agent.critic_np.layers[-1].weight.shape[0]
        self.obs = shared_zeros(batch_size * obs_dim).reshape(batch_size, obs_dim)
        self.returns = shared_zeros(batch_size * self.num_values).reshape(batch_size, self.num_values)
        self.old_values = shared_zeros(batch_size * self.num_values).reshape(batch_size, self.num_values)
        self._ints = shared_zeros(_INTS, np.int64)
        self._floats = shared_zeros(_VALUE_LOSS + self.num_values, np.float64)
        self._seq = 0
        wake_read, wake_write = os.pipe()
        parent = os.getpid()
        # Only a process forked from the main thread may ask to die with its parent: Linux sends
        # PR_SET_PDEATHSIG when the forking *thread* ends. prctl is looked up before the fork.
        prctl = _prctl() if threading.current_thread() is threading.main_thread() else None
        with warnings.catch_warnings():
            # Python 3.12+ warns on forking a process with threads (the physics pool's): the child
            # runs numpy on its own memory only and takes none of their locks.
            warnings.simplefilter("ignore", DeprecationWarning)
            pid = os.fork()
        if pid == 0:  # the critic process
            # Keep only the standard streams and the wake-up pipe: an inherited descriptor would
            # hold the parent's locks (a store's flock), pipes and other critic processes' ends open.
            os.closerange(3, wake_read)
            os.closerange(wake_read + 1, _max_fd())
            code = 0
            try:
                self._serve(wake_read, parent, prctl)
            except BaseException:  # noqa: BLE001 - report and die; the main process raises
                traceback.print_exc()
                code = 1
            os._exit(code)
        os.close(wake_read)
        self.pid, self._wake = pid, wake_write
        self._finalizer = weakref.finalize(self, _shut_down, pid, wake_write)

    # ------------------------------------------------------------------ the main process's side
    def begin(self, clip: float, vf_coef: float, clip_vloss: bool, minibatch_size: int) -> None:
        """Wake the critic process for an update with these settings (Adam's rate and step count
        are read from the optimiser)."""
        ints, floats = self._ints, self._floats
        ints[_STEP] = self.optimizer.step_count
        ints[_CLIP_VLOSS] = int(clip_vloss)
        ints[_SIZE] = minibatch_size
        floats[_CLIP], floats[_VF_COEF], floats[_LR] = clip, vf_coef, self.optimizer.lr
        self._write(b"u")

    def gather(self, obs: np.ndarray, returns: np.ndarray, old_values: np.ndarray, order: np.ndarray) -> None:
        """Shuffle the critic's inputs of this epoch into the shared buffers (the critic process is
        between minibatches: :meth:`gradient_scale` has seen its last gradient)."""
        np.take(obs, order, axis=0, out=self.obs)
        np.take(returns, order, axis=0, out=self.returns)
        np.take(old_values, order, axis=0, out=self.old_values)

    def start(self, start: int) -> None:
        """Let the critic process take the minibatch that begins at sample ``start`` of the epoch."""
        self._seq += 1
        self._ints[_START] = start
        self._ints[_GO] = self._seq  # after _START: x86-64 keeps the order of the two stores

    def gradient_scale(self) -> float:
        """Wait for the critic's gradient, then return the clip's scale of the whole gradient
        (``clip_grad_norm_``'s ``max_norm / (norm + 1e-6)``; applied where below 1) and pass it on."""
        self._wait(_READY, self._seq)
        grads = self.agent.grads
        scale = self.max_grad_norm / (math.sqrt(float(np.dot(grads, grads))) + 1e-6)
        self._floats[_SCALE] = scale
        self._ints[_SCALED] = self._seq
        return scale

    def finish(self) -> np.ndarray:
        """End the update: wait until the critic's last Adam step is done; returns the last
        minibatch's value loss of each head."""
        self.start(_END)
        self._wait(_DONE, self._seq)
        # float32 as the serial step's loss (the rollout's arrays are), so that its sum is the same
        return self._floats[_VALUE_LOSS:].astype(self.agent.flat.values.dtype)

    def close(self) -> None:
        """End the critic process (killed if it does not stop at once)."""
        self._finalizer()

    def abandon(self) -> None:
        """Kill the critic process wherever it is (an update that will not be finished)."""
        if self._finalizer.detach() is None:
            return
        try:
            os.kill(self.pid, signal.SIGKILL)
            os.waitpid(self.pid, 0)
        except (ProcessLookupError, ChildProcessError):
            pass
        os.close(self._wake)

    @property
    def alive(self) -> bool:
        return self._finalizer.alive

    def _write(self, command: bytes) -> None:
        if not self.alive:
            raise CriticProcessError(f"the critic process (pid {self.pid}) was closed")
        try:
            os.write(self._wake, command)
        except OSError as exc:
            raise CriticProcessError(f"the critic process (pid {self.pid}) is gone ({exc})") from None

    def _wait(self, slot: int, value: int) -> None:
        _spin_until(self._ints, slot, value, self._check_alive)

    def _check_alive(self) -> None:
        try:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
        except ChildProcessError:
            pid, status = self.pid, -1
        if pid:
            self._finalizer.detach()
            raise CriticProcessError(f"the critic process (pid {self.pid}) ended (wait status {status}) in the "
                                     "middle of an update; its error, if any, is printed above")

    # ------------------------------------------------------------------ the critic process's side
    def _serve(self, wake: int, parent: int, prctl) -> None:
        # Ctrl-C and a group's SIGTERM are for the main process, which keeps a checkpoint and then
        # ends this one (a close, a closed pipe or, if it dies, PR_SET_PDEATHSIG).
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if prctl is not None:
            prctl(1, signal.SIGKILL, 0, 0, 0)  # 1 = PR_SET_PDEATHSIG: killed with the main process
        if os.getppid() != parent:  # it died before the request took effect
            os._exit(1)
        while os.read(wake, 1) == b"u":  # EOF (the main process closed or died) or b"x": stop
            self._update(parent)

    def _update(self, parent: int) -> None:
        ints, floats, agent, optimizer = self._ints, self._floats, self.agent, self.optimizer
        optimizer.step_count, optimizer.lr = int(ints[_STEP]), float(floats[_LR])
        clip, vf_coef = float(floats[_CLIP]), float(floats[_VF_COEF])
        clip_vloss, size = bool(ints[_CLIP_VLOSS]), int(ints[_SIZE])
        weights = [vf_coef] * self.num_values
        dtype = agent.flat.values.dtype
        while True:
            self._seq += 1
            self._wait_parent(_GO, self._seq, parent)
            start = int(ints[_START])
            if start == _END:
                ints[_DONE] = self._seq
                return
            mb = slice(start, start + size)
            # The serial step's operations on the critic's outputs (ppo_loss, ppo_gradient).
            acts = agent.critic_np.forward(self.obs[mb])
            loss = value_loss(acts[-1], self.returns[mb], self.old_values[mb], clip, clip_vloss, dtype)
            agent.critic_np.backward(acts, value_gradient(loss.d_value, weights, dtype))
            floats[_VALUE_LOSS:] = loss.value
            ints[_READY] = self._seq
            self._wait_parent(_SCALED, self._seq, parent)
            scale = float(floats[_SCALE])
            if scale < 1.0:
                agent.grads[self.critic_part] *= scale
            optimizer.step(agent.grads, [self.critic_part])

    def _wait_parent(self, slot: int, value: int, parent: int) -> None:
        def check_parent() -> None:
            if os.getppid() != parent:
                os._exit(1)

        _spin_until(self._ints, slot, value, check_parent)


def _spin_until(ints: np.ndarray, slot: int, value: int, check: Callable[[], None]) -> None:
    """Spin until ``ints[slot] >= value``; after ~150 us yield the core at each spin and call
    ``check`` (which raises or exits if the other process is gone) every ``_LIVENESS_S`` seconds."""
    spins, next_check = 0, 0.0
    while ints[slot] < value:
        spins += 1
        if spins > _YIELD_AFTER:
            os.sched_yield()
            now = time.monotonic()
            if now >= next_check:
                check()
                next_check = now + _LIVENESS_S


def _shut_down(pid: int, wake: int) -> None:
    """Tell the critic process to stop and reap it; kill it if it does not stop (it may be waiting
    for a step that an interrupt cut short)."""
    try:
        os.write(wake, b"x")
    except OSError:
        pass
    os.close(wake)
    deadline = time.monotonic() + _REAP_S
    try:
        while os.waitpid(pid, os.WNOHANG)[0] == 0:
            if time.monotonic() > deadline:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                return
            time.sleep(0.001)
    except (ChildProcessError, ProcessLookupError):
        pass


def _prctl():
    """libc's ``prctl`` where there is one, else ``None``."""
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


def _max_fd() -> int:
    try:
        return int(os.sysconf("SC_OPEN_MAX"))
    except (OSError, ValueError):
        return 1 << 16


def _in_shared_memory(vector: np.ndarray) -> bool:
    """Whether ``vector``'s memory is an ``mmap`` (as :func:`shared_zeros` makes it)."""
    base = vector
    while isinstance(base, np.ndarray) and base.base is not None:
        base = base.base
    if isinstance(base, memoryview):
        base = base.obj
    return isinstance(base, mmap.mmap)
