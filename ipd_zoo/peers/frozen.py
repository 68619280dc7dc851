"""Frozen peers: deterministic policies that watch the learner.

A peer maps the *raw* task observation to the action it would take, applying its own
observation normalisation on the way in. Three kinds are accepted (see :func:`as_peer`):

* any callable mapping observations ``(B, obs_dim)`` to actions ``(B, act_dim)``;
* a ``torch.nn.Module`` doing the same (a plain MLP is converted to :class:`FrozenMLP`);
* :class:`FrozenMLP`, the project's framework-free format: numpy weights plus the
  normalisation statistics. This is what the population store saves.

:class:`PeerGroup` evaluates a whole peer set at once. Peers that share an MLP
architecture are stacked so that nine peers cost one batched numpy call, not nine.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

__all__ = ["FrozenMLP", "PeerGroup", "as_peer", "ACTIVATIONS"]


def _identity(x: np.ndarray) -> np.ndarray:
    return x


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (np.tanh(0.5 * x) + 1.0)


#: Element-wise activations the frozen format understands, by name.
ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "tanh": np.tanh,
    "relu": _relu,
    "sigmoid": _sigmoid,
    "identity": _identity,
}


@dataclass(frozen=True, eq=False)
class FrozenMLP:
    """A frozen deterministic MLP policy with its own observation normalisation.

    ``action = offset + scale * f_L(... f_1(z @ W_1 + b_1) ...)`` where
    ``z = clip((obs - obs_mean) / obs_std, -obs_clip, obs_clip)``.

    :param weights: one ``(in, out)`` matrix per layer.
    :param biases: one ``(out,)`` vector per layer.
    :param activations: one name from :data:`ACTIVATIONS` per layer (the last one is the
        output squashing, ``"tanh"`` for the project's actors).
    :param obs_mean: mean subtracted from the raw observation (``None``: no normalisation).
    :param obs_std: standard deviation dividing it (``None``: no normalisation).
    :param obs_clip: bound applied to the normalised observation (``None``: no clipping).
    :param action_scale: optional per-dimension scale applied to the network output.
    :param action_offset: optional per-dimension offset added after scaling.
    :param action_std: optional ``(act_dim,)`` standard deviation of the Gaussian policy the
        network is the mean of (state-independent, as the project's actors' log-std parameter):
        positive and finite. Only ``metric="w2"`` reads it; it does not change the actions.
    :param states: the :class:`~ipd_zoo.peers.states.StateSample` of states this policy
        visited, which the ``"state"`` metric compares with (``None``: none recorded). Not part
        of :meth:`to_arrays`: the store keeps it in a file of its own.
    """

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activations: tuple[str, ...]
    obs_mean: np.ndarray | None = None
    obs_std: np.ndarray | None = None
    obs_clip: float | None = None
    action_scale: np.ndarray | None = None
    action_offset: np.ndarray | None = None
    action_std: np.ndarray | None = None
    states: Any = None
    _fns: tuple[Callable[[np.ndarray], np.ndarray], ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # Copy everything: a frozen peer must not change when its source does.
        weights = tuple(np.array(w, dtype=np.float64, copy=True) for w in self.weights)
        biases = tuple(np.array(b, dtype=np.float64, copy=True).reshape(-1) for b in self.biases)
        activations = tuple(str(a) for a in self.activations)
        if not weights:
            raise ValueError("FrozenMLP needs at least one layer")
        if not (len(weights) == len(biases) == len(activations)):
            raise ValueError(
                f"FrozenMLP got {len(weights)} weight matrices, {len(biases)} bias vectors and "
                f"{len(activations)} activations; one of each per layer is required"
            )
        for i, (w, b) in enumerate(zip(weights, biases)):
            if w.ndim != 2:
                raise ValueError(f"layer {i} weight must be 2-D (in, out), got shape {w.shape}")
            if b.shape != (w.shape[1],):
                raise ValueError(f"layer {i} bias has shape {b.shape}, expected ({w.shape[1]},)")
            if i and w.shape[0] != weights[i - 1].shape[1]:
                raise ValueError(
                    f"layer {i} takes {w.shape[0]} inputs but layer {i - 1} gives {weights[i - 1].shape[1]}"
                )
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
                raise ValueError(f"layer {i} has non-finite weights")
        unknown = [a for a in activations if a not in ACTIVATIONS]
        if unknown:
            raise ValueError(f"unknown activation(s) {unknown}; known: {sorted(ACTIVATIONS)}")
        obs_dim = weights[0].shape[0]
        act_dim = weights[-1].shape[1]
        mean = _optional_vector(self.obs_mean, obs_dim, "obs_mean")
        std = _optional_vector(self.obs_std, obs_dim, "obs_std")
        if (mean is None) != (std is None):
            raise ValueError("obs_mean and obs_std must be given together")
        if std is not None and np.any(std <= 0):
            raise ValueError("obs_std must be strictly positive")
        clip = None if self.obs_clip is None else float(self.obs_clip)
        if clip is not None and not clip > 0:
            raise ValueError(f"obs_clip must be positive, got {clip}")
        if self.states is not None:
            _check_states(self.states, obs_dim)
        scale = _optional_vector(self.action_scale, act_dim, "action_scale")
        offset = _optional_vector(self.action_offset, act_dim, "action_offset")
        action_std = _optional_vector(self.action_std, act_dim, "action_std")
        if action_std is not None and np.any(action_std <= 0):
            raise ValueError(f"action_std must be strictly positive, got {action_std}")
        for name, value in (
            ("weights", weights),
            ("biases", biases),
            ("activations", activations),
            ("obs_mean", mean),
            ("obs_std", std),
            ("obs_clip", clip),
            ("action_scale", scale),
            ("action_offset", offset),
            ("action_std", action_std),
            ("_fns", tuple(ACTIVATIONS[a] for a in activations)),
        ):
            object.__setattr__(self, name, value)
        for array in (*weights, *biases, mean, std, scale, offset, action_std):
            if array is not None:
                array.flags.writeable = False

    # ------------------------------------------------------------------ description
    @property
    def obs_dim(self) -> int:
        return int(self.weights[0].shape[0])

    @property
    def act_dim(self) -> int:
        return int(self.weights[-1].shape[1])

    @property
    def layer_sizes(self) -> tuple[int, ...]:
        """``(obs_dim, hidden_1, ..., act_dim)``."""
        return (self.obs_dim, *(int(w.shape[1]) for w in self.weights))

    @property
    def architecture(self) -> dict[str, Any]:
        """A JSON-ready description: layer sizes, activations and normalisation mode."""
        return {
            "kind": "mlp",
            "layer_sizes": list(self.layer_sizes),
            "activations": list(self.activations),
            "normalised": self.obs_mean is not None,
            "obs_clip": self.obs_clip,
        }

    @property
    def stack_key(self) -> tuple:
        """Peers with the same key can be evaluated in one stacked call."""
        return (self.layer_sizes, self.activations, self.action_scale is not None)

    # ------------------------------------------------------------------ evaluation
    def normalise(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_mean is None:
            return obs
        z = (obs - self.obs_mean) / self.obs_std
        if self.obs_clip is not None:
            z = np.clip(z, -self.obs_clip, self.obs_clip)
        return z

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions for a batch of raw observations ``(B, obs_dim)``."""
        h = self.normalise(np.asarray(obs, dtype=np.float64))
        for w, b, fn in zip(self.weights, self.biases, self._fns):
            h = fn(h @ w + b)
        if self.action_scale is not None:
            h = h * self.action_scale
        if self.action_offset is not None:
            h = h + self.action_offset
        return h

    # ------------------------------------------------------------------ (de)serialisation
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Flat name -> array mapping (for ``np.savez``); inverse of :meth:`from_arrays`."""
        arrays: dict[str, np.ndarray] = {}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            arrays[f"w{i}"] = w
            arrays[f"b{i}"] = b
        for name in ("obs_mean", "obs_std", "action_scale", "action_offset", "action_std"):
            value = getattr(self, name)
            if value is not None:
                arrays[name] = value
        return arrays

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], activations: Sequence[str], obs_clip: float | None = None
    ) -> "FrozenMLP":
        n = len(activations)
        missing = [k for i in range(n) for k in (f"w{i}", f"b{i}") if k not in arrays]
        if missing:
            raise ValueError(f"frozen MLP arrays are missing {missing}")
        return cls(
            weights=tuple(arrays[f"w{i}"] for i in range(n)),
            biases=tuple(arrays[f"b{i}"] for i in range(n)),
            activations=tuple(activations),
            obs_mean=arrays.get("obs_mean"),
            obs_std=arrays.get("obs_std"),
            obs_clip=obs_clip,
            action_scale=arrays.get("action_scale"),
            action_offset=arrays.get("action_offset"),
            action_std=arrays.get("action_std"),  # absent in stores frozen before metric "w2"
        )

    @classmethod
    def from_torch(
        cls,
        module: Any,
        *,
        obs_mean: np.ndarray | None = None,
        obs_std: np.ndarray | None = None,
        obs_clip: float | None = None,
        action_scale: np.ndarray | None = None,
        action_offset: np.ndarray | None = None,
        action_std: np.ndarray | None = None,
    ) -> "FrozenMLP":
        """Freeze a torch MLP: ``nn.Sequential`` of ``Linear`` layers and element-wise activations.

        A final ``Linear`` with no activation after it gets ``"identity"``.

        :raises TypeError: when the module is not such an MLP.
        """
        layers = mlp_layers_from_torch(module)
        if layers is None:
            raise TypeError(
                f"{type(module).__name__} is not an nn.Sequential of Linear layers and "
                f"element-wise activations ({', '.join(_TORCH_ACTIVATIONS)}); wrap it with as_peer() instead"
            )
        weights, biases, activations = layers
        return cls(weights, biases, activations, obs_mean, obs_std, obs_clip, action_scale, action_offset, action_std)


def _check_states(states: Any, obs_dim: int) -> None:
    from .states import StateSample  # the sample's module imports nothing of this one

    if not isinstance(states, StateSample):
        raise TypeError(f"states must be a StateSample or None, got {type(states).__name__}")
    if states.obs_dim != obs_dim:
        raise ValueError(f"the state sample holds observations of size {states.obs_dim}, the policy takes {obs_dim}")


def _optional_vector(value: Any, size: int, name: str) -> np.ndarray | None:
    if value is None:
        return None
    array = np.array(value, dtype=np.float64, copy=True).reshape(-1)
    if array.shape != (size,):
        raise ValueError(f"{name} has {array.size} entries, expected {size}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return array


_TORCH_ACTIVATIONS = ("Tanh", "ReLU", "Sigmoid", "Identity")


def mlp_layers_from_torch(module: Any) -> tuple[list, list, list] | None:
    """``(weights, biases, activations)`` of a plain torch MLP, or ``None`` if it is not one."""
    try:
        import torch.nn as nn
    except ImportError:  # pragma: no cover - torch is a dependency, but peers need not be
        return None
    if not isinstance(module, nn.Sequential):
        return None
    weights: list[np.ndarray] = []
    biases: list[np.ndarray] = []
    activations: list[str] = []
    for child in module:
        if isinstance(child, nn.Linear):
            if weights and len(activations) < len(weights):
                activations.append("identity")  # Linear followed directly by Linear
            w = child.weight.detach().cpu().double().numpy().T
            b = child.bias.detach().cpu().double().numpy() if child.bias is not None else np.zeros(w.shape[1])
            weights.append(w)
            biases.append(b)
        elif type(child).__name__ in _TORCH_ACTIVATIONS:
            if len(activations) != len(weights) - 1:
                return None  # activation before any Linear, or two in a row
            activations.append(type(child).__name__.lower())
        else:
            return None
    if not weights:
        return None
    if len(activations) < len(weights):
        activations.append("identity")
    return weights, biases, activations


# ---------------------------------------------------------------------- other peer kinds
class PeerOutputError(TypeError):
    """A peer's output could not be read as actions (the message says why; the group names the peer)."""


class CallablePeer:
    """Wraps a user callable ``(B, obs_dim) -> (B, act_dim)`` (also used for torch modules)."""

    def __init__(self, fn: Callable[[np.ndarray], Any], name: str | None = None):
        self.fn = fn
        self.name = name or getattr(fn, "__name__", type(fn).__name__)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        out = self.fn(obs)
        try:
            return np.asarray(out, dtype=np.float64)
        except (TypeError, ValueError) as exc:  # strings, None, an (action, state) tuple...
            raise PeerOutputError(
                f"returned actions that are not an array of numbers ({type(out).__name__}: {exc}); "
                "a peer must return a (B, act_dim) array of floats"
            ) from None

    def __repr__(self) -> str:
        return f"CallablePeer({self.name})"


class TorchPeer:
    """A torch module that is not a plain MLP: evaluated under ``no_grad`` in float32."""

    def __init__(self, module: Any):
        import torch

        self._torch = torch
        self.module = module
        module.eval()
        try:
            self._dtype = next(module.parameters()).dtype
        except StopIteration:
            self._dtype = torch.float32

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        with self._torch.no_grad():
            out = self.module(self._torch.as_tensor(np.asarray(obs), dtype=self._dtype))
        return out.detach().cpu().double().numpy()

    def __repr__(self) -> str:
        return f"TorchPeer({type(self.module).__name__})"


def as_peer(obj: Any) -> Any:
    """Turn a user-supplied policy into a peer callable.

    ``FrozenMLP`` is returned as is; a plain torch MLP becomes a ``FrozenMLP`` (fast, batched);
    any other torch module becomes a :class:`TorchPeer`; any other callable a :class:`CallablePeer`.
    An object with an ``action_probabilities`` method (discrete peers) is returned as is.

    :raises TypeError: when ``obj`` is not callable.
    """
    if isinstance(obj, (FrozenMLP, CallablePeer, TorchPeer)):
        return obj
    if hasattr(obj, "action_probabilities"):
        return obj
    try:
        import torch.nn as nn

        if isinstance(obj, nn.Module):
            layers = mlp_layers_from_torch(obj)
            if layers is not None:  # an action_std attribute (metric "w2") goes with the weights
                return FrozenMLP(*layers, action_std=_numpy_or_none(getattr(obj, "action_std", None)))
            return TorchPeer(obj)
    except ImportError:  # pragma: no cover
        pass
    if callable(obj):
        return CallablePeer(obj)
    raise TypeError(f"a peer must be callable (observations -> actions), got {type(obj).__name__}")


def _numpy_or_none(value: Any) -> Any:
    """A torch tensor as a numpy array (anything else as it is)."""
    return value.detach().cpu().double().numpy() if hasattr(value, "detach") else value


# ---------------------------------------------------------------------- batched evaluation
def _largest_within(inv: np.ndarray) -> np.ndarray:
    """Per entry, the largest ``t >= 0`` with ``fl(t * inv) <= 1.0`` (``inf`` where ``inv == 0``).

    Rounded multiplication by ``inv >= 0`` is monotone, so for every ``v >= 0`` the comparison
    ``v > t`` decides exactly what ``v * inv > 1.0`` does, bit for bit, without the product.

    :param inv: non-negative finite factors.
    """
    inv = np.asarray(inv, dtype=np.float64)
    pos = inv > 0
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        t = np.where(pos, 1.0 / np.where(pos, inv, 1.0), np.inf)  # within an ulp or two of the answer
        for _ in range(64):
            down = pos & (t * inv > 1.0)
            if not down.any():
                break
            t = np.where(down, np.nextafter(t, 0.0), t)
        for _ in range(64):
            up = np.nextafter(t, np.inf)
            grow = pos & (up * inv <= 1.0)
            if not grow.any():
                break
            t = np.where(grow, up, t)
    return t


class _StackedMLPs:
    """Several FrozenMLPs with one architecture, evaluated in one batched pass.

    Observation normalisation is folded into the first layer (``W/std``, ``b - mean/std @ W``),
    which turns it into a single matrix product shared by all peers. Clipping is kept exact:
    when an observation falls outside the window where no peer clips, the unfolded path runs.
    """

    def __init__(self, mlps: Sequence[FrozenMLP]):
        self.size = len(mlps)
        first = mlps[0]
        dim = first.obs_dim
        self.hidden0 = int(first.weights[0].shape[1])
        w0, b0, lo, hi = [], [], [], []
        for m in mlps:
            mean = m.obs_mean if m.obs_mean is not None else np.zeros(dim)
            std = m.obs_std if m.obs_std is not None else np.ones(dim)
            w = m.weights[0] / std[:, None]
            w0.append(w)
            b0.append(m.biases[0] - (mean / std) @ m.weights[0])
            clip = m.obs_clip if (m.obs_clip is not None and m.obs_mean is not None) else np.inf
            lo.append(mean - clip * std)
            hi.append(mean + clip * std)
        self.w0 = np.concatenate(w0, axis=1)  # (D, M*H0)
        self.b0 = np.concatenate(b0)  # (M*H0,)
        safe_lo, safe_hi = np.max(lo, axis=0), np.min(hi, axis=0)
        self.any_clip = bool(np.any(np.isfinite(safe_lo)) or np.any(np.isfinite(safe_hi)))
        # No peer clips iff max |obs - centre| / half-width <= 1 (dims nobody clips get weight 0).
        finite = np.isfinite(safe_lo) & np.isfinite(safe_hi)
        lo0, hi0 = np.where(finite, safe_lo, 0.0), np.where(finite, safe_hi, 0.0)
        # Peers' windows disjoint (or touching) in some dimension: every observation clips for some peer.
        self.always_exact = bool(np.any(finite & (hi0 <= lo0)))
        self.safe_centre = 0.5 * (lo0 + hi0)
        self.safe_inv_half = np.where(hi0 > lo0, 2.0 / np.where(hi0 > lo0, hi0 - lo0, 1.0), 0.0)
        # The test "|obs - centre| * inv_half > 1" as one comparison: the same decision, one call less.
        self.safe_reach = _largest_within(self.safe_inv_half)
        self.raw_w0 = np.stack([m.weights[0] for m in mlps])  # (M, D, H0), exact path only
        self.raw_b0 = np.stack([m.biases[0] for m in mlps])[:, None, :]
        self.means = np.stack([m.obs_mean if m.obs_mean is not None else np.zeros(dim) for m in mlps])[:, None]
        self.stds = np.stack([m.obs_std if m.obs_std is not None else np.ones(dim) for m in mlps])[:, None]
        self.clips = np.array(
            [m.obs_clip if (m.obs_clip is not None and m.obs_mean is not None) else np.inf for m in mlps]
        )[:, None, None]
        self.neg_clips = -self.clips
        self.ws = [np.stack([m.weights[i] for m in mlps]) for i in range(1, len(first.weights))]
        self.bs = [np.stack([m.biases[i] for m in mlps])[:, None, :] for i in range(1, len(first.weights))]
        self.fns = first._fns
        self.all_tanh = all(a == "tanh" for a in first.activations)
        self.scale = None if first.action_scale is None else np.stack([m.action_scale for m in mlps])[:, None]
        self.offset = (
            None
            if all(m.action_offset is None for m in mlps)
            else np.stack([m.action_offset if m.action_offset is not None else np.zeros(m.act_dim) for m in mlps])[
                :, None
            ]
        )

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``(B, D)`` raw observations -> ``(M, B, A)`` actions."""
        batch = obs.shape[0]
        tanh = self.all_tanh  # the common case runs in place: these arrays are tiny, allocations count
        if self.any_clip and (
            self.always_exact
            or np.count_nonzero(np.abs(obs - self.safe_centre) > self.safe_reach)
        ):
            # (M, B, D), exact. np.maximum/np.minimum in place give np.clip's values without
            # its Python wrapper, which costs more than the arithmetic at these sizes.
            z = np.subtract(obs, self.means)
            np.divide(z, self.stds, out=z)
            np.maximum(z, self.neg_clips, out=z)
            np.minimum(z, self.clips, out=z)
            h = np.matmul(z, self.raw_w0)
            h += self.raw_b0
        else:
            h = obs @ self.w0  # normalisation folded in: one product for all peers, (B, M*H0)
            h += self.b0
            if batch == 1:  # the per-agent views: one reshape gives the same (M, 1, H0) values
                h = h.reshape(self.size, 1, self.hidden0)
            else:
                h = h.reshape(batch, self.size, self.hidden0).transpose(1, 0, 2)  # (M, B, H0)
        h = np.tanh(h, out=h) if tanh else self.fns[0](h)
        for w, b, fn in zip(self.ws, self.bs, self.fns[1:]):
            h = np.matmul(h, w)
            h += b
            h = np.tanh(h, out=h) if tanh else fn(h)
        if self.scale is not None:
            h = h * self.scale
        if self.offset is not None:
            h = h + self.offset
        return h


class PeerGroup:
    """A fixed, ordered set of peers evaluated together.

    :param peers: peer policies (anything :func:`as_peer` accepts).
    :param obs_dim: the task's observation size, checked against every peer.
    :param act_dim: the task's action size, checked against every peer.

    ``group(obs)`` maps ``(B, obs_dim)`` observations to ``(M, B, act_dim)`` actions; peers of
    one MLP architecture share one batched call.
    """

    def __init__(self, peers: Sequence[Any], obs_dim: int, act_dim: int):
        self.peers = []
        for j, peer in enumerate(peers):
            try:
                self.peers.append(as_peer(peer))
            except ValueError as exc:  # a torch MLP whose action_std FrozenMLP refuses: say which peer
                raise ValueError(f"peer_{j}: {exc}") from None
        self.obs_dim = obs_dim
        self.act_dim = act_dim
        for j, peer in enumerate(self.peers):
            if isinstance(peer, FrozenMLP):
                if peer.obs_dim != obs_dim:
                    raise ValueError(
                        f"peer_{j} expects observations of size {peer.obs_dim}, the task gives {obs_dim}"
                    )
                if peer.act_dim != act_dim:
                    raise ValueError(f"peer_{j} outputs actions of size {peer.act_dim}, the task takes {act_dim}")
        # Group stackable MLPs; everything else is evaluated on its own.
        groups: dict[tuple, list[int]] = {}
        self._singles: list[int] = []
        for j, peer in enumerate(self.peers):
            if isinstance(peer, FrozenMLP):
                groups.setdefault(peer.stack_key, []).append(j)
            else:
                self._singles.append(j)
        self._stacks = [(np.array(idx), _StackedMLPs([self.peers[j] for j in idx])) for idx in groups.values()]
        # Fast path: one stack holding every peer in order.
        self._single_stack = (
            self._stacks[0][1]
            if len(self._stacks) == 1 and not self._singles and list(self._stacks[0][0]) == list(range(len(self.peers)))
            else None
        )
        #: ``group(obs)`` with no dispatch: the stacked evaluation itself when one stack holds every
        #: peer in order (the per-step path calls this; a Python call level is not free per step)
        self.evaluate: Callable[[np.ndarray], np.ndarray] = (
            self._single_stack if self._single_stack is not None else self._evaluate_parts
        )

    def __len__(self) -> int:
        return len(self.peers)

    @property
    def num_batched_calls(self) -> int:
        """How many separate evaluations one call costs (1 when all peers share an MLP shape)."""
        return len(self._stacks) + len(self._singles)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``(B, obs_dim)`` observations -> ``(M, B, act_dim)`` actions of every peer, in order."""
        return self.evaluate(obs)

    def _evaluate_parts(self, obs: np.ndarray) -> np.ndarray:
        """Several stacks and/or single peers, gathered into one ``(M, B, act_dim)`` array."""
        batch = obs.shape[0]
        out = np.empty((len(self.peers), batch, self.act_dim))
        for idx, stack in self._stacks:
            out[idx] = stack(obs)
        for j in self._singles:
            try:
                actions = np.asarray(self.peers[j](obs), dtype=np.float64)
            except PeerOutputError as exc:
                raise ValueError(f"peer_{j} {exc}") from None
            except Exception as exc:  # the user's own code failed: say which peer, keep the cause chained
                raise ValueError(f"peer_{j} failed on observations of shape {obs.shape}: {type(exc).__name__}: {exc}") from exc
            if actions.shape != (batch, self.act_dim):
                raise ValueError(
                    f"peer_{j} returned actions of shape {actions.shape} for {batch} observations, "
                    f"expected {(batch, self.act_dim)}"
                )
            if not np.all(np.isfinite(actions)):
                raise ValueError(f"peer_{j} returned NaN or infinite actions")
            out[j] = actions
        return out
