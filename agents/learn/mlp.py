"""Small tanh MLPs computed in numpy, forward and backward, on one flat parameter vector.

PPO's networks are small (128-128 by default) and its minibatches small (64 samples). On a CPU core such a
step is bound by per-call overhead, not arithmetic: PyTorch's dispatcher and autograd engine
cost ~5-10 us per op, numpy's ~1 us. So the update runs here, by hand: a forward pass that
keeps its activations, a backward pass that writes each parameter's gradient straight into
one flat gradient vector, and :class:`FlatParameters` that lays every parameter of a
``torch.nn.Module`` over one flat buffer, so that torch (checkpoints, freezing, tests) and
numpy (the update) see the same memory.

Layers use torch's ``nn.Linear`` layout: weight ``(out, in)``, ``y = x @ W.T + b``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch

__all__ = ["FlatParameters", "NumpyMLP", "Allocate"]

#: ``(size,) -> a zeroed float32 vector``: where flat vectors live (``np.zeros``, or memory shared with
#: another process, :func:`agents.learn.critic_process.shared_zeros`).
Allocate = Callable[[int], np.ndarray]


def _zeros(size: int) -> np.ndarray:
    return np.zeros(size, dtype=np.float32)


class FlatParameters:
    """Every parameter of ``module`` re-homed onto one contiguous float32 vector.

    After construction ``module``'s parameters are views of :attr:`values` (so a numpy write
    is a torch write, and ``load_state_dict`` copies into the vector), and :attr:`grads` is a
    vector of the same layout for the gradients. :meth:`views` gives each parameter's numpy
    view, in ``module.parameters()`` order.

    :param module: a module whose parameters are all float32.
    :param allocate: makes the two vectors (by default in this process's memory).
    """

    def __init__(self, module: torch.nn.Module, allocate: Allocate = _zeros):
        params = list(module.parameters())
        if any(p.dtype != torch.float32 for p in params):
            raise ValueError("FlatParameters needs float32 parameters")
        self._sizes = [p.numel() for p in params]
        self._shapes = [tuple(p.shape) for p in params]
        values = allocate(sum(self._sizes))
        values[:] = torch.cat([p.detach().reshape(-1) for p in params]).numpy()
        flat = torch.from_numpy(values)
        offset = 0
        for p, n in zip(params, self._sizes):
            p.data = flat[offset : offset + n].view_as(p)
            offset += n
        self.tensor = flat
        self.values: np.ndarray = values
        self.grads: np.ndarray = allocate(values.size)

    @property
    def size(self) -> int:
        return self.values.size

    def views(self, flat: np.ndarray) -> list[np.ndarray]:
        """Per-parameter views of a vector laid out like :attr:`values`."""
        out, offset = [], 0
        for n, shape in zip(self._sizes, self._shapes):
            out.append(flat[offset : offset + n].reshape(shape))
            offset += n
        return out


@dataclass
class _Layer:
    weight: np.ndarray  #: ``(out, in)``
    bias: np.ndarray
    grad_weight: np.ndarray
    grad_bias: np.ndarray
    tanh: bool


class NumpyMLP:
    """A tanh MLP over parameter views; optionally a tanh on the output too.

    :param weights: per layer, the ``(out, in)`` weight view.
    :param biases: per layer, the bias view.
    :param grad_weights: the weights' gradient views (written by :meth:`backward`).
    :param grad_biases: the biases' gradient views.
    :param squash: a tanh after the last layer.
    """

    def __init__(
        self,
        weights: Sequence[np.ndarray],
        biases: Sequence[np.ndarray],
        grad_weights: Sequence[np.ndarray],
        grad_biases: Sequence[np.ndarray],
        squash: bool,
    ):
        n = len(weights)
        self.layers = [
            _Layer(w, b, gw, gb, tanh=i < n - 1 or squash)
            for i, (w, b, gw, gb) in enumerate(zip(weights, biases, grad_weights, grad_biases))
        ]

    def forward(self, x: np.ndarray) -> list[np.ndarray]:
        """Every layer's output, the input first and the network's output last (for :meth:`backward`)."""
        acts = [x]
        for layer in self.layers:
            h = x @ layer.weight.T
            h += layer.bias
            if layer.tanh:
                np.tanh(h, out=h)
            acts.append(h)
            x = h
        return acts

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.forward(x)[-1]

    def backward(self, acts: list[np.ndarray], grad_out: np.ndarray) -> None:
        """Write d loss / d parameters into the gradient views, given d loss / d output.

        :param acts: what :meth:`forward` returned for this batch.
        :param grad_out: ``(B, out)`` gradient of the loss with respect to the output.
        """
        g = grad_out
        for i in range(len(self.layers) - 1, -1, -1):
            layer = self.layers[i]
            if layer.tanh:
                out = acts[i + 1]
                g = g * (1.0 - out * out)
            np.matmul(g.T, acts[i], out=layer.grad_weight)
            g.sum(axis=0, out=layer.grad_bias)
            if i:
                g = g @ layer.weight
