"""Bootstrap intervals, the permutation test and verdicts, against values worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from agents.reporting.intervals import (
    Interval,
    bootstrap_difference_interval,
    bootstrap_interval,
    bootstrap_ratio_interval,
    permutation_test,
    sign_flip_test,
    verdict,
)


def test_permutation_test_is_exact_for_small_samples():
    # 20 splits of {1..6} into 3 + 3; only {1,2,3}|{4,5,6} and its mirror reach |diff| = 3.
    assert permutation_test([1, 2, 3], [4, 5, 6]) == pytest.approx(2 / 20)
    # Identical samples: every split is at least as extreme as a difference of 0.
    assert permutation_test([1.0, 1.0], [1.0, 1.0]) == 1.0


def test_permutation_test_counts_ties_as_extreme():
    # {0, 0, 1} vs {1, 1}: observed |1/3 - 1| = 2/3. Of the 10 splits, the group of three sums
    # to 1 in 3 (|1/3 - 1| = 2/3), to 2 in 6 (1/6) and to 3 in 1 (1): 4 are as extreme.
    assert permutation_test([0.0, 0.0, 1.0], [1.0, 1.0]) == pytest.approx(4 / 10)


def test_monte_carlo_permutation_is_seeded_and_never_zero():
    rng = np.random.default_rng(1)
    a, b = rng.normal(0, 1, 30), rng.normal(5, 1, 30)  # C(60, 30) splits: Monte Carlo
    p1 = permutation_test(a, b, resamples=500, seed=3)
    assert p1 == permutation_test(a, b, resamples=500, seed=3)
    assert p1 == pytest.approx(1 / 501)


def test_sign_flip_test_is_exact_for_few_pairs():
    # Differences 1, 2, 3: of the 8 sign patterns only +++ and --- reach |mean| = 2.
    assert sign_flip_test([1.0, 2.0, 3.0]) == pytest.approx(2 / 8)
    # 1, -1: the observed mean is 0 and every pattern is at least as extreme.
    assert sign_flip_test([1.0, -1.0]) == 1.0
    # 4, 1, 1: |mean| 2. With +4 the patterns' means are 2, 4/3, 4/3 and 2/3, and their mirrors
    # the same with -: only +++ and --- reach 2.
    assert sign_flip_test([4.0, 1.0, 1.0]) == pytest.approx(2 / 8)


def test_monte_carlo_sign_flip_is_seeded_and_never_zero():
    d = np.full(20, 3.0)  # 2**20 patterns: Monte Carlo; only the two all-alike ones reach 3
    p = sign_flip_test(d, resamples=400, seed=2)
    assert p == sign_flip_test(d, resamples=400, seed=2)
    assert p == pytest.approx(1 / 401)
    with pytest.raises(ValueError, match="at least one"):
        sign_flip_test([])


def test_bootstrap_of_two_points_covers_both():
    # Resampled means of [0, 1] are 0, 0.5, 1 with probability 1/4, 1/2, 1/4: a 95 % interval
    # must reach both ends.
    got = bootstrap_interval([0.0, 1.0], seed=0)
    assert (got.estimate, got.low, got.high, got.n) == (0.5, 0.0, 1.0, 2)


def test_bootstrap_of_a_constant_is_a_point_and_one_member_is_its_own_interval():
    assert bootstrap_interval([3.0, 3.0, 3.0]) == Interval(3.0, 3.0, 3.0, 0.95, 3)
    assert bootstrap_interval([7.0]) == Interval(7.0, 7.0, 7.0, 0.95, 1)


def test_bootstrap_is_repeatable_and_nested_by_level():
    x = [3562.0, 3536.0, 1222.0, 3400.0, 3300.0]
    wide = bootstrap_interval(x, level=0.95, seed=5)
    assert wide == bootstrap_interval(x, level=0.95, seed=5)
    narrow = bootstrap_interval(x, level=0.5, seed=5)
    assert wide.low <= narrow.low <= narrow.estimate <= narrow.high <= wide.high
    med = bootstrap_interval(x, np.median, seed=5)
    assert med.estimate == 3400.0 and min(x) <= med.low <= med.high <= max(x)


def test_ratio_and_difference_intervals():
    ratio = bootstrap_ratio_interval([2.0, 2.0], [1.0, 1.0])
    assert (ratio.estimate, ratio.low, ratio.high) == (2.0, 2.0, 2.0)
    diff = bootstrap_difference_interval([5.0, 5.0, 5.0], [1.0, 3.0])
    # mean(b*) takes 1, 2, 3 with probability 1/4, 1/2, 1/4: the difference 4, 3, 2.
    assert (diff.estimate, diff.low, diff.high) == (3.0, 2.0, 4.0)
    with pytest.raises(ValueError, match="mean is 0"):
        bootstrap_ratio_interval([1.0], [0.0, 0.0])


def test_verdicts_come_from_the_interval_not_the_point():
    assert verdict(Interval(1.3, 1.1, 1.5), 1.0) == "above"
    assert verdict(Interval(0.7, 0.5, 0.9), 1.0) == "below"
    # A point well above the reference with an interval that reaches below it decides nothing.
    assert verdict(Interval(1.4, 0.9, 1.9), 1.0) == "indistinguishable"


@pytest.mark.parametrize("bad", [[1.0, float("nan")], [float("inf")]])
def test_non_finite_input_is_refused(bad):
    with pytest.raises(ValueError, match="non-finite"):
        bootstrap_interval(bad)
    with pytest.raises(ValueError, match="non-finite"):
        permutation_test(bad, [1.0])
