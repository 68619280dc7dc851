"""Input checks shared by every view: one message for one mistake, whichever view made it."""

from __future__ import annotations

import os
import warnings
from typing import Any, Mapping

import numpy as np

from ..core.constraint import ConstraintSpec

__all__ = ["as_array", "check_box_action", "check_discrete_action", "check_gaussian", "check_probabilities", "one_hot", "refuse_unexpected", "resolve_spec"]


def as_array(value: Any, what: str) -> np.ndarray:
    """``value`` as a numpy array, converted once (lists, numpy arrays, CPU torch tensors...).

    :param value: any array-like.
    :param what: the name in the message (``"learner's action"``).
    :raises TypeError: naming ``what`` when numpy cannot read it (a GPU tensor, a tensor that
        requires grad, a ragged list), with numpy's or torch's own advice.
    """
    try:
        return np.asarray(value)
    except (TypeError, ValueError, RuntimeError) as exc:  # torch raises RuntimeError for tensors needing grad
        raise TypeError(f"{what} cannot be read as a numpy array: {exc}") from None


def check_box_action(action: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``action`` as an array of ``shape``, numeric and finite; else a ``ValueError``/``TypeError`` naming ``what``.

    The array returned is what the caller must use from then on (step the task with it): it
    is the one that was checked, converted once.
    """
    try:  # inline, not as_array: this runs every step, and a try costs (next to) nothing until it raises
        array = np.asarray(action)
    except (TypeError, ValueError, RuntimeError):
        array = as_array(action, what)  # raises, naming what
    if array.shape != shape:
        raise ValueError(f"{what} has shape {array.shape}, expected {shape}")
    kind = array.dtype.kind
    if kind not in "fiu":
        raise TypeError(f"{what} must be numeric, got dtype {array.dtype}")
    # Integers are always finite. For floats, two element-wise calls are cheaper per step than
    # a ufunc reduction, and unlike a sum they cannot overflow (no warning on huge entries).
    if kind == "f" and np.count_nonzero(np.isfinite(array)) != array.size:
        raise ValueError(f"{what} contains NaN or infinite values: {_one_line(array)}")
    return array


def check_gaussian(rows: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``[mean, std]`` row(s) of ``shape`` (the last axis ``2 A``): numeric, finite, std > 0.

    :param rows: the learner's Gaussian, ``(2 A,)`` or ``(K, 2 A)``.
    :param what: the name in the message (``"the learner's [mean, std] ..."``).
    """
    array = check_box_action(rows, shape, what)
    std = array[..., shape[-1] // 2 :]
    if np.count_nonzero(std > 0) != std.size:
        raise ValueError(f"{what}: the std (the second half) must be > 0, got {_one_line(std)}")
    return array


def _one_line(array: np.ndarray) -> str:
    """numpy's text of ``array`` on one line (a batch prints a row a line)."""
    return str(array).replace("\n", "")


def check_discrete_action(action: Any, n: int, shape: tuple[int, ...], what: str) -> np.ndarray:
    """Integer action(s) of ``shape`` inside ``Discrete(n)``, as the checked array."""
    array = as_array(action, what)
    if array.shape != shape or not np.issubdtype(array.dtype, np.integer):
        raise ValueError(f"{what} must be {'an integer' if not shape else f'integers of shape {shape}'}, got {action!r}")
    if ((array < 0) | (array >= n)).any():
        raise ValueError(f"{what} {array.tolist()} is outside Discrete({n})")
    return array


def check_probabilities(probs: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    """Action probabilities of ``shape``: non-negative, summing to 1 along the last axis."""
    array = check_box_action(probs, shape, f"{what} probabilities").astype(np.float64)
    if (array < 0).any() or (np.abs(array.sum(axis=-1) - 1.0) > 1e-5).any():
        raise ValueError(f"{what} probabilities must be non-negative and sum to 1, got {array}")
    return array


def one_hot(actions: Any, n: int) -> np.ndarray:
    """Integer action(s) as one-hot vector(s) over ``n`` actions (for D_TV against probabilities)."""
    return np.eye(n)[np.asarray(actions, dtype=np.int64)]


def resolve_spec(peers: Any, constraint: ConstraintSpec | None, threshold: float | None) -> ConstraintSpec:
    """The constraint spec of a view (see :meth:`ConstraintSpec.resolve`), requiring r0 whenever
    there are peers to compare with: ``threshold=`` or a spec.

    A threshold given with no peers is legal (the plain task) but almost always a mistake
    (a typo'd store, an empty list): it warns.

    :param peers: the view's ``peers=`` as given (a store path counts as peers).
    :param constraint: the view's ``constraint=``.
    :param threshold: the view's ``threshold=``, the spec's shorthand.
    """
    spec = ConstraintSpec.resolve(constraint, threshold)  # refuses a bad value before asking for a missing one
    if constraint is None and threshold is None and _has_peers(peers):
        raise ValueError(
            "threshold= is required when there are peers (the minimal uniqueness r0), "
            "or constraint=ConstraintSpec(threshold=...)"
        )
    if constraint is None and threshold is not None and not _has_peers(peers):
        warnings.warn(
            "a threshold was given but there are no peers: the constraint never fires and this is the plain "
            "task (check the peers you meant to pass)",
            UserWarning,
            stacklevel=4,
        )
    return spec


def refuse_unexpected(view: str, unexpected: Mapping[str, Any], threshold: float | None) -> None:
    """A ``TypeError`` for keyword arguments ``view`` does not take: a constraint setting given
    on its own names the spec to write instead; anything else is Python's usual message.

    :param view: the callable's name, for the message.
    :param unexpected: the keyword arguments left over.
    :param threshold: the view's ``threshold=``, shown in the replacement.
    """
    ConstraintSpec.refuse_loose_settings(unexpected, threshold)
    if unexpected:
        raise TypeError(f"{view}() got an unexpected keyword argument {next(iter(unexpected))!r}")


def _has_peers(peers: Any) -> bool:
    if isinstance(peers, (str, os.PathLike)):
        return True
    try:
        return len(peers) > 0
    except TypeError:
        return True
