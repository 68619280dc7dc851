"""The one registry of distance metrics: every env view, evaluation, the report and the command
line's ``--metric`` look a metric up here by name (docs/mechanics.md, "Adding a metric").

A metric is a :class:`Metric` record: a batched function ``fn(a, b)`` giving the distances
between two arrays ``(..., A)`` along their last axis, and what it compares (its ``kind``).
The built-ins ``l2``, ``l1``, ``tv`` and ``w2`` also carry the step pipeline's fast path; a
metric added with :func:`register_metric` is computed by its ``fn`` everywhere. The built-in
``state`` and ``state-kernel`` (kind ``"state"``) compare the learner's *states* with the states
each peer visited (:mod:`ipd_zoo.envs.state_scorer`: the nearest visited state, or the kernel
similarity to them all); their ``fn`` is the distance between two standardised states.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np

try:  # np.einsum minus its Python wrapper, which only forwards to this when optimize=False
    from numpy._core.multiarray import c_einsum as _einsum
except ImportError:  # pragma: no cover - numpy < 2 keeps it under numpy.core
    try:
        from numpy.core.multiarray import c_einsum as _einsum
    except ImportError:
        _einsum = np.einsum

__all__ = [
    "CONSTRAINT_KINDS",
    "KINDS",
    "Metric",
    "MetricNames",
    "check_metric",
    "get_metric",
    "metric_names",
    "register_metric",
    "unregister_metric",
]

#: What a metric compares. ``"action"``: two deterministic actions of a Box task (the
#: constraint's ``metric`` is one of these); ``"probabilities"``: two action distributions of a
#: Discrete task (``tv``, which Discrete tasks always use); ``"gaussian"``: two diagonal
#: Gaussian policies on one state, each row ``[mean, std]`` (``(..., 2 A)``, see
#: :func:`~ipd_zoo.core.gaussian.gaussian_rows`; ``w2``); ``"state"``: the learner's state and
#: the states a peer visited (``state``: peers then carry a :class:`~ipd_zoo.peers.StateSample`
#: and no policy is called).
KINDS = ("action", "probabilities", "gaussian", "state")
#: The kinds a Box task's constraint (``ConstraintSpec.metric``, ``--metric``) may use.
CONSTRAINT_KINDS = ("action", "gaussian", "state")

DistanceFn = Callable[[np.ndarray, np.ndarray], np.ndarray]
#: The pipeline's layout: peer actions ``(M, K, A)`` and the learner's ``(K, A)`` -> ``(K, M)``.
PipelineFn = Callable[[np.ndarray, np.ndarray], np.ndarray]

_NAME = re.compile(r"[a-z][a-z0-9_.-]*")


@dataclass(frozen=True)
class Metric:
    """One registered metric.

    :param name: how the constraint spec, the envs and ``--metric`` name it.
    :param fn: ``fn(a, b)`` with ``a``, ``b`` float64 arrays of one shape ``(..., A)``: the
        distances ``(...)``, non-negative and zero where the rows are equal.
    :param kind: what it compares, one of :data:`KINDS`.
    :param fast: the built-ins' step-pipeline path (``None`` for added metrics: ``fn`` is used).
    """

    name: str
    fn: DistanceFn
    kind: str = "action"
    fast: PipelineFn | None = None

    @property
    def builtin(self) -> bool:
        """One of ``l2``, ``l1``, ``tv``: never replaced or removed."""
        return self.name in _BUILTIN


def _l2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    diff = a - b
    return np.sqrt(np.einsum("...i,...i->...", diff, diff))


def _w2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # W2 between diagonal Gaussians is sqrt(||mu1 - mu2||^2 + ||sigma1 - sigma2||^2): the
    # Euclidean distance between the [mean, std] rows, so exactly L2 on them (and the
    # pipeline's L2 path), which keeps every view and evaluation on the same number.
    return _l2(a, b)


def _l1(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b).sum(axis=-1)


def _l2_fast(actions: np.ndarray, mu: np.ndarray) -> np.ndarray:
    diff = actions - mu
    # One 3-D reduction serves every K: per row it sums the same terms in the same order as a
    # 2-D one, and the K = 1 reshapes it saves are calls per step.
    distances = _einsum("mka,mka->km", diff, diff)
    np.sqrt(distances, out=distances)
    return distances


def _l1_fast(actions: np.ndarray, mu: np.ndarray) -> np.ndarray:
    diff = actions - mu  # a fresh array: the reduction may work in it
    return np.add.reduce(np.abs(diff, out=diff), axis=2).T


_REGISTRY: dict[str, Metric] = {
    "l2": Metric("l2", _l2, "action", _l2_fast),
    "l1": Metric("l1", _l1, "action", _l1_fast),
    # sum |p - q|: the paper's D_TV with the factor 1/2 dropped, computed as L1 on probabilities.
    "tv": Metric("tv", _l1, "probabilities", _l1_fast),
    # W2 (not W2^2) between the Gaussian policies: with equal stds it is the l2 action distance,
    # so r0 keeps the action's units (docs/mechanics.md, "Wasserstein-2").
    "w2": Metric("w2", _w2, "gaussian", _l2_fast),
    # nearest-state distance in the peer's standardised space: the pipeline's StateScorer computes it
    "state": Metric("state", _l2, "state"),
    # one minus the kernel similarity to the peer's whole sample (the MMD's cross term, per step)
    "state-kernel": Metric("state-kernel", _l2, "state"),
}
_BUILTIN = frozenset(_REGISTRY)


def metric_names(kind: str | tuple[str, ...] | None = None) -> tuple[str, ...]:
    """The registered metrics' names, in registration order (only those of ``kind`` if given,
    a kind or a tuple of kinds)."""
    return tuple(name for name, m in _REGISTRY.items() if kind is None or m.kind in _kinds(kind))


def _kinds(kind: str | tuple[str, ...]) -> tuple[str, ...]:
    return (kind,) if isinstance(kind, str) else tuple(kind)


class MetricNames(Sequence):
    """The names of the registered metrics of one kind, read afresh on every use.

    The command line's ``--metric`` choices are this view, so a metric registered before the
    parser is built (or the config validated) is a valid choice.
    """

    def __init__(self, kind: str | tuple[str, ...] | None = None):
        self.kind = kind

    def __getitem__(self, index):  # type: ignore[override]
        return metric_names(self.kind)[index]

    def __len__(self) -> int:
        return len(metric_names(self.kind))

    def __iter__(self) -> Iterator[str]:
        return iter(metric_names(self.kind))

    def __contains__(self, name: object) -> bool:
        return name in metric_names(self.kind)

    def __repr__(self) -> str:
        return repr(metric_names(self.kind))


def get_metric(name: str, kind: str | tuple[str, ...] | None = None) -> Metric:
    """The registered metric ``name``.

    :param kind: if given, the metric must be of this kind (or of one of these kinds).
    :raises ValueError: unknown name, or a metric of another kind; the message names the known ones.
    """
    if not isinstance(name, str):
        raise TypeError(f"a metric is named by a string, got {type(name).__name__} {name!r}")
    metric = _REGISTRY.get(name)
    if metric is None:
        raise ValueError(
            f"unknown metric {name!r}; expected one of {metric_names(kind)} (add one with ipd_zoo.register_metric)"
        )
    if kind is not None and metric.kind not in _kinds(kind):
        wanted = " or ".join(_WHAT.get(k, k) for k in _kinds(kind))
        raise ValueError(
            f"metric {name!r} compares {_WHAT[metric.kind]}, not {wanted}; "
            f"expected one of {metric_names(kind)}"
        )
    return metric


def check_metric(metric: str, kind: str | tuple[str, ...] | None = None) -> str:
    """Return ``metric`` if registered (and of ``kind``, if given), else raise ``ValueError`` naming the known ones."""
    return get_metric(metric, kind).name


_WHAT = {
    "action": "deterministic actions (Box tasks)",
    "probabilities": "action probabilities (Discrete tasks always use 'tv')",
    "gaussian": "Gaussian policies as [mean, std] rows (Box tasks)",
    "state": "the learner's states with the states each peer visited",
}


def register_metric(name: str, fn: DistanceFn, *, kind: str = "action", replace: bool = False) -> Metric:
    """Add a distance metric that the constraint spec, every env view, evaluation, the report
    and ``--metric`` then accept.

    ``fn`` is checked once on a tiny batch: it must return one distance per row pair
    (the shape of the inputs without their last axis), finite, non-negative, and zero for
    identical inputs.

    :param name: lower-case letters, digits, ``_``, ``-`` or ``.``, starting with a letter.
    :param fn: ``fn(a, b) -> distances``; ``a`` and ``b`` are float64 arrays of one shape
        ``(..., A)`` and the distances ``(...)`` are taken over the last axis.
    :param kind: what it compares, one of :data:`KINDS` (``"action"``: deterministic actions;
        ``"gaussian"``: ``[mean, std]`` rows of diagonal Gaussian policies, std > 0).
    :param replace: replace a metric added earlier under ``name`` (never a built-in).
    :return: the registered :class:`Metric`.
    :raises ValueError: a bad or taken name, an unknown kind, or ``fn`` failing the check.
    :raises TypeError: ``fn`` is not callable.
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(
            f"a metric name must be lower-case letters, digits, '_', '-' or '.', starting with a letter; got {name!r}"
        )
    if name in _BUILTIN:
        raise ValueError(f"metric {name!r} is built in and cannot be replaced; register yours under another name")
    if name in _REGISTRY and not replace:
        raise ValueError(f"metric {name!r} is already registered; pass replace=True to replace it")
    if not callable(fn):
        raise TypeError(f"metric {name!r}: fn must be a callable fn(a, b) -> distances, got {type(fn).__name__}")
    registrable = tuple(k for k in KINDS if k != "state")  # a state metric is the pipeline's own computation
    if kind not in registrable:
        raise ValueError(f"metric {name!r}: unknown kind {kind!r}; expected one of {registrable}")
    _check_function(name, fn, kind)
    metric = Metric(name, fn, kind)
    _REGISTRY[name] = metric
    return metric


def unregister_metric(name: str) -> None:
    """Remove a metric added with :func:`register_metric` (envs built with it keep their copy).

    :raises ValueError: a built-in or an unknown name.
    """
    if name in _BUILTIN:
        raise ValueError(f"metric {name!r} is built in and cannot be removed")
    if name not in _REGISTRY:
        raise ValueError(f"metric {name!r} is not registered")
    del _REGISTRY[name]


def _check_function(name: str, fn: DistanceFn, kind: str) -> None:
    """Call ``fn`` on a ``(2, 3, 4)`` batch: one distance per row pair, finite, >= 0, 0 on equal rows."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 2, 3, 4))
    if kind == "probabilities":  # rows that are distributions
        a, b = np.exp(a) / np.exp(a).sum(-1, keepdims=True), np.exp(b) / np.exp(b).sum(-1, keepdims=True)
    elif kind == "gaussian":  # [mean, std] rows: the second half positive
        a, b = (np.concatenate([x[..., :2], np.exp(x[..., 2:])], axis=-1) for x in (a, b))
    try:
        apart = np.asarray(fn(a, b), dtype=np.float64)
        same = np.asarray(fn(a, a.copy()), dtype=np.float64)
    except Exception as exc:
        raise ValueError(f"metric {name!r}: fn failed on two arrays of shape {a.shape}: {type(exc).__name__}: {exc}") from exc
    if apart.shape != a.shape[:-1] or same.shape != a.shape[:-1]:
        raise ValueError(
            f"metric {name!r}: fn gave distances of shape {apart.shape} for inputs of shape {a.shape}; "
            f"expected {a.shape[:-1]} (one distance per row, the last axis reduced)"
        )
    if not np.isfinite(apart).all() or (apart < 0).any():
        raise ValueError(f"metric {name!r}: fn gave negative or non-finite distances: {apart.ravel()}")
    if not (np.abs(same) <= 1e-12).all():  # NaN fails too
        raise ValueError(f"metric {name!r}: fn gave distances {same.ravel()} between identical inputs; expected 0")
