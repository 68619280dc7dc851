"""Adam on one flat numpy parameter vector (the update of :class:`torch.optim.Adam`).

With every parameter in one vector (:class:`~agents.learn.mlp.FlatParameters`) a step is a handful
of whole-vector numpy operations, with the same arithmetic as ``torch.optim.Adam``
(``amsgrad=False``, no weight decay): bias-corrected moments and ``eps`` added after the
square root.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import numpy as np
import torch

__all__ = ["FlatAdam"]


class FlatAdam:
    """Adam over ``params`` (updated in place) from gradients laid out the same way.

    :param params: the flat float32 parameter vector.
    :param lr: learning rate (PPO anneals it through :attr:`lr`).
    :param betas: moment decay rates.
    :param eps: added to the root of the second moment (PPO uses 1e-5).
    :param allocate: makes the moment vectors (by default in this process's memory; memory shared
        with another process lets it step a part, :mod:`agents.learn.critic_process`).
    """

    def __init__(self, params: np.ndarray, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 allocate: Callable[[int], np.ndarray] | None = None):
        self.params = params
        self.lr = float(lr)
        self.betas = betas
        self.eps = eps
        self.step_count = 0
        make = allocate or (lambda size: np.zeros(size, dtype=params.dtype))
        self.exp_avg = make(params.size)
        self.exp_avg_sq = make(params.size)
        self._buffer = make(params.size)

    def step(self, grads: np.ndarray, parts: Sequence[slice] | None = None) -> None:
        """One Adam step with these gradients, of every parameter or of ``parts`` alone.

        Every operation is elementwise, so stepping the vector in parts (one process each)
        gives the numbers of one whole step, bit for bit.
        """
        self.step_count += 1
        for part in parts if parts is not None else (slice(None),):
            self._update(grads[part], self.exp_avg[part], self.exp_avg_sq[part], self._buffer[part], self.params[part])

    def _update(self, grads: np.ndarray, m: np.ndarray, v: np.ndarray, buf: np.ndarray, params: np.ndarray) -> None:
        b1, b2 = self.betas
        m *= b1
        m += (1.0 - b1) * grads
        v *= b2
        np.multiply(grads, grads, out=buf)
        buf *= 1.0 - b2
        v += buf
        np.sqrt(v, out=buf)
        buf *= 1.0 / math.sqrt(1.0 - b2**self.step_count)
        buf += self.eps
        np.divide(m, buf, out=buf)
        buf *= self.lr / (1.0 - b1**self.step_count)
        params -= buf

    def state_dict(self) -> dict[str, Any]:
        return {
            "step": self.step_count,
            "exp_avg": self.exp_avg.copy(),
            "exp_avg_sq": self.exp_avg_sq.copy(),
            "lr": self.lr,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s output, or a ``torch.optim.Adam`` state over the same
        parameters in the same order (checkpoints written before the update moved to numpy)."""
        if "param_groups" in state:
            state = _from_torch_adam(state, self.params.size)
        for name in ("exp_avg", "exp_avg_sq"):
            saved = np.asarray(state[name], dtype=self.params.dtype)
            if saved.shape != self.params.shape:
                raise ValueError(f"optimizer state {name!r} has shape {saved.shape}, parameters {self.params.shape}")
            getattr(self, name)[:] = saved
        self.step_count = int(state["step"])
        self.lr = float(state["lr"])


def _from_torch_adam(state: dict[str, Any], size: int) -> dict[str, Any]:
    """A ``torch.optim.Adam.state_dict()`` as this class's state (one flat vector per moment)."""
    group = state["param_groups"][0]
    per_param = [state["state"][i] for i in group["params"]]
    if not per_param:
        return {"step": 0, "exp_avg": np.zeros(size), "exp_avg_sq": np.zeros(size), "lr": group["lr"]}

    def flat(key: str) -> np.ndarray:
        return torch.cat([s[key].detach().reshape(-1).float() for s in per_param]).numpy()

    return {"step": int(per_param[0]["step"]), "exp_avg": flat("exp_avg"), "exp_avg_sq": flat("exp_avg_sq"),
            "lr": group["lr"]}
