"""The state-space distance (RBF-kernel MMD in a standardised space) against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.evaluation.state_distance import StateSpace, mmd, nearest_and_mean, noise_floor, state_distance_matrix, thin


def test_two_single_points_give_the_closed_form():
    # One state each: MMD^2 = k(x,x) + k(y,y) - 2 k(x,y) = 2 - 2 exp(-d^2 / (2 h^2)).
    space = StateSpace(mean=np.zeros(2), scale=np.array([1.0, 2.0]), bandwidth=1.5)
    x, y = np.array([[0.0, 0.0]]), np.array([[3.0, 4.0]])
    d2 = 3.0**2 + (4.0 / 2.0) ** 2  # the second dimension is scaled by 2
    assert mmd(x, y, space) == pytest.approx(math.sqrt(2 - 2 * math.exp(-d2 / (2 * 1.5**2))))


def test_two_point_samples_by_hand():
    space = StateSpace(mean=np.zeros(1), scale=np.ones(1), bandwidth=1.0)
    x, y = np.array([[0.0], [1.0]]), np.array([[2.0]])
    k = lambda d: math.exp(-(d**2) / 2)  # noqa: E731
    kxx = (1 + 1 + 2 * k(1)) / 4
    kyy = 1.0
    kxy = (k(2) + k(1)) / 2
    assert mmd(x, y, space) == pytest.approx(math.sqrt(kxx + kyy - 2 * kxy))


def test_fit_standardises_by_the_reference_and_takes_the_median_bandwidth():
    ref = [np.array([[0.0, 5.0], [2.0, 5.0]]), np.array([[4.0, 5.0]])]
    space = StateSpace.fit(ref)
    assert space.mean.tolist() == [2.0, 5.0]
    assert space.scale[0] == pytest.approx(np.std([0.0, 2.0, 4.0]))
    assert space.scale[1] == 1.0  # a constant dimension is not scaled
    z = np.array([-2.0, 0.0, 2.0]) / np.std([0.0, 2.0, 4.0])
    pair = sorted(abs(a - b) for i, a in enumerate(z) for j, b in enumerate(z) if i != j)
    assert space.bandwidth == pytest.approx(np.median(pair))


def test_the_matrix_is_a_symmetric_metric_with_zero_diagonal():
    rng = np.random.default_rng(0)
    samples = [rng.normal(m, 1, (200, 3)) for m in (0.0, 0.5, 3.0)]
    space = StateSpace.fit(samples)
    d = state_distance_matrix(samples, space)
    assert np.allclose(d, d.T) and np.all(np.diag(d) == 0)
    assert d[0, 1] < d[0, 2]  # farther distributions are farther apart
    assert d[0, 2] <= d[0, 1] + d[1, 2] + 1e-12  # the triangle inequality
    assert 0 <= d.max() <= math.sqrt(2)
    assert mmd(samples[0], samples[0], space) == pytest.approx(0.0, abs=1e-7)


def test_noise_floor_is_below_a_real_difference():
    rng = np.random.default_rng(1)
    repeats = [rng.normal(0, 1, (300, 2)) for _ in range(3)]
    other = rng.normal(2, 1, (300, 2))
    space = StateSpace.fit(repeats)
    floor = noise_floor(repeats, space)
    assert 0 < floor < mmd(repeats[0], other, space)


def test_nearest_and_mean_leave_the_member_out():
    d = np.array([[0.0, 1.0, 3.0], [1.0, 0.0, 2.0], [3.0, 2.0, 0.0]])
    assert nearest_and_mean(d, 0, [0, 1, 2]) == (1.0, 2.0)
    assert nearest_and_mean(d, 2, [0]) == (3.0, 3.0)
    assert all(math.isnan(v) for v in nearest_and_mean(d, 0, [0]))


def test_thin_keeps_ends_and_bad_states_are_refused():
    x = np.arange(10.0).reshape(10, 1)
    assert thin(x, 4)[:, 0].tolist() == [0.0, 3.0, 6.0, 9.0]
    space = StateSpace(np.zeros(1), np.ones(1), 1.0)
    with pytest.raises(ValueError, match="do not match"):
        mmd(np.zeros((3, 2)), np.zeros((3, 1)), space)
    with pytest.raises(ValueError, match="non-finite"):
        mmd(np.array([[np.nan]]), np.zeros((3, 1)), space)
