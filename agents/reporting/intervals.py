"""Intervals and tests for population figures, so that a verdict never rests on a point estimate.

A population has few members (3-10), so every figure the report prints about it carries a
bootstrap interval over members, and every method-vs-PPO comparison a permutation test:

* :func:`bootstrap_interval` - percentile bootstrap of a statistic of one sample (members);
* :func:`bootstrap_ratio_interval` - the same for ``stat(a) / stat(b)`` with both samples
  resampled independently (relative uniqueness: a method's members against PPO's);
* :func:`bootstrap_difference_interval` - the same for ``mean(a) - mean(b)`` (a method's
  return against PPO's);
* :func:`permutation_test` - two-sided p-value of a difference in means, exact (every split
  enumerated) when the number of splits is small, Monte Carlo otherwise;
* :func:`sign_flip_test` - the same for paired figures (two settings on the same seeds): the
  sign of each pair's difference is what is permuted;
* :func:`verdict` - ``"above"``, ``"below"`` or ``"indistinguishable"``: where an interval lies
  against a reference value (1 for a ratio, PPO's value for a return).

Every function takes a ``seed`` and is deterministic for a given seed.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Callable, Literal, Sequence

import numpy as np

__all__ = [
    "Interval",
    "bootstrap_interval",
    "bootstrap_ratio_interval",
    "bootstrap_difference_interval",
    "permutation_test",
    "sign_flip_test",
    "verdict",
    "Verdict",
]

Verdict = Literal["above", "below", "indistinguishable"]
Statistic = Callable[[np.ndarray], float]

#: Resamples of a bootstrap unless told otherwise (enough for 2-digit interval ends).
DEFAULT_RESAMPLES = 10_000


@dataclass(frozen=True)
class Interval:
    """A point estimate and its ``level`` confidence interval ``[low, high]``."""

    estimate: float
    low: float
    high: float
    level: float = 0.95
    n: int = 0  #: members behind the estimate (of the first sample, for a ratio)

    def as_dict(self) -> dict[str, float | int]:
        """``{"estimate", "low", "high", "level", "n"}`` for JSON and CSV files."""
        return {"estimate": self.estimate, "low": self.low, "high": self.high, "level": self.level, "n": self.n}

    def __str__(self) -> str:
        return f"{self.estimate:.3g} [{self.low:.3g}, {self.high:.3g}]"


def _sample(values: Sequence[float] | np.ndarray, what: str) -> np.ndarray:
    x = np.asarray(values, dtype=float).reshape(-1)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{what} has non-finite values: {x.tolist()}")
    return x


def _check_level(level: float) -> None:
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")


def _percentiles(draws: np.ndarray, level: float) -> tuple[float, float]:
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(draws, [tail, 1.0 - tail])
    return float(low), float(high)


def bootstrap_interval(
    values: Sequence[float] | np.ndarray,
    statistic: Statistic = np.mean,
    *,
    level: float = 0.95,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> Interval:
    """The percentile-bootstrap interval of ``statistic`` over the members in ``values``.

    With one member the interval is the point itself (a single member says nothing about the
    spread; the report labels such a figure by its ``n``).

    :param values: one figure per member.
    :param statistic: maps a resampled ``(n,)`` array to a number (default: the mean).
    :param level: the interval's coverage.
    :param resamples: bootstrap resamples.
    :param seed: seed of the resampling.
    """
    _check_level(level)
    x = _sample(values, "the sample")
    if x.size == 0:
        raise ValueError("bootstrap_interval needs at least one value")
    estimate = float(statistic(x))
    if x.size == 1:
        return Interval(estimate, estimate, estimate, level, 1)
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, x.size, size=(resamples, x.size))
    draws = np.array([statistic(x[row]) for row in picks]) if statistic is not np.mean else x[picks].mean(axis=1)
    low, high = _percentiles(draws, level)
    return Interval(estimate, low, high, level, int(x.size))


def _resampled_means(
    a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray, level: float, resamples: int, seed: int,
    caller: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Both samples checked, and ``resamples`` bootstrap means of each, resampled on its own."""
    _check_level(level)
    x, y = _sample(a, "the first sample"), _sample(b, "the second sample")
    if x.size == 0 or y.size == 0:
        raise ValueError(f"{caller} needs at least one value in each sample")
    rng = np.random.default_rng(seed)
    mean_x = x[rng.integers(0, x.size, size=(resamples, x.size))].mean(axis=1)
    mean_y = y[rng.integers(0, y.size, size=(resamples, y.size))].mean(axis=1)
    return x, y, mean_x, mean_y


def bootstrap_ratio_interval(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    *,
    level: float = 0.95,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> Interval:
    """The interval of ``mean(a) / mean(b)``, each sample resampled on its own.

    :param a: the method's members (e.g. their uniqueness).
    :param b: the reference members (e.g. plain PPO's), with a mean that is not zero.
    """
    x, y, mean_x, mean_y = _resampled_means(a, b, level, resamples, seed, "bootstrap_ratio_interval")
    if y.mean() == 0:
        raise ValueError("the reference sample's mean is 0: the ratio is undefined")
    keep = mean_y != 0
    low, high = _percentiles(mean_x[keep] / mean_y[keep], level)
    return Interval(float(x.mean() / y.mean()), low, high, level, int(x.size))


def bootstrap_difference_interval(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    *,
    level: float = 0.95,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> Interval:
    """The interval of ``mean(a) - mean(b)``, each sample resampled on its own.

    :param a: the method's members (e.g. their returns).
    :param b: the reference members (e.g. plain PPO's).
    """
    x, y, mean_x, mean_y = _resampled_means(a, b, level, resamples, seed, "bootstrap_difference_interval")
    low, high = _percentiles(mean_x - mean_y, level)
    return Interval(float(x.mean() - y.mean()), low, high, level, int(x.size))


def permutation_test(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    *,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> float:
    """Two-sided p-value for ``mean(a) != mean(b)`` under exchangeable labels.

    Every split of the pooled members into groups of ``len(a)`` and ``len(b)`` is enumerated
    when there are at most ``resamples`` of them (5 vs 5: 252 splits), so the p-value is exact;
    otherwise ``resamples`` random splits are drawn and the observed split counts as one of
    them (the p-value is never 0).

    :param a: one figure per member of the first population.
    :param b: one figure per member of the second.
    """
    x, y = _sample(a, "the first sample"), _sample(b, "the second sample")
    if x.size == 0 or y.size == 0:
        raise ValueError("permutation_test needs at least one value in each sample")
    pooled = np.concatenate([x, y])
    n, total = x.size, pooled.sum()
    observed = abs(x.mean() - y.mean())
    # A split's statistic from the first group's sum alone: |s/n - (total - s)/m|.
    m = y.size
    tolerance = 1e-12 * max(1.0, float(np.abs(pooled).max()))

    def stat(first_sums: np.ndarray) -> np.ndarray:
        return np.abs(first_sums / n - (total - first_sums) / m)

    splits = math.comb(pooled.size, n)
    if splits <= resamples:
        sums = np.array([pooled[list(c)].sum() for c in itertools.combinations(range(pooled.size), n)])
        return float(np.mean(stat(sums) >= observed - tolerance))
    rng = np.random.default_rng(seed)
    sums = np.array([pooled[rng.permutation(pooled.size)[:n]].sum() for _ in range(resamples)])
    return float((1 + np.sum(stat(sums) >= observed - tolerance)) / (resamples + 1))


def sign_flip_test(
    differences: Sequence[float] | np.ndarray,
    *,
    resamples: int = DEFAULT_RESAMPLES,
    seed: int = 0,
) -> float:
    """Two-sided p-value for a mean paired difference of 0 (each pair's sign exchangeable).

    For two settings run on the same seeds: under "no effect" each seed's difference is as likely
    to have either sign. Every one of the ``2**n`` sign patterns is enumerated when there are at
    most ``resamples`` of them (10 seeds: 1024), so the p-value is exact; otherwise ``resamples``
    random patterns are drawn and the observed one counts as one of them (never 0).

    :param differences: one ``a - b`` per seed.
    """
    d = _sample(differences, "the differences")
    if d.size == 0:
        raise ValueError("sign_flip_test needs at least one difference")
    observed = abs(d.mean())
    tolerance = 1e-12 * max(1.0, float(np.abs(d).max()))
    if 2 ** d.size <= resamples:
        signs = np.array(list(itertools.product((1.0, -1.0), repeat=d.size)))
        return float(np.mean(np.abs(signs @ d / d.size) >= observed - tolerance))
    rng = np.random.default_rng(seed)
    signs = rng.choice((1.0, -1.0), size=(resamples, d.size))
    return float((1 + np.sum(np.abs(signs @ d / d.size) >= observed - tolerance)) / (resamples + 1))


def verdict(interval: Interval, reference: float) -> Verdict:
    """Where ``interval`` lies against ``reference``: wholly above, wholly below, or neither.

    :param interval: e.g. a relative uniqueness's interval (``reference`` 1), or the interval of
        a method's mean return minus PPO's (``reference`` 0).
    """
    if interval.low > reference:
        return "above"
    if interval.high < reference:
        return "below"
    return "indistinguishable"
