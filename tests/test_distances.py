"""Theorem 1 (the population distance D^rho is a metric) as property tests, and the uniqueness helpers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ipd_zoo import FrozenMLP, action_distance, population_distance, tv_distance, uniqueness, uniqueness_matrix

SETTINGS = settings(max_examples=100, deadline=None)
TOL = 1e-9


def linear_tanh(rng, obs_dim, act_dim):
    """A random policy s -> tanh(s W + b) (a one-layer FrozenMLP)."""
    return FrozenMLP(
        (rng.normal(size=(obs_dim, act_dim)),), (rng.normal(size=act_dim),), ("tanh",)
    )


def two_layer(rng, obs_dim, act_dim):
    return FrozenMLP(
        (rng.normal(size=(obs_dim, 6)), rng.normal(size=(6, act_dim))),
        (rng.normal(size=6), rng.normal(size=act_dim)),
        ("tanh", "tanh"),
        obs_mean=rng.normal(size=obs_dim),
        obs_std=rng.uniform(0.5, 2.0, size=obs_dim),
        obs_clip=2.0,
    )


def softmax_policy(rng, obs_dim, n_actions):
    """A random policy s -> softmax(s W + b): action probabilities, for D_TV."""
    w, b = rng.normal(size=(obs_dim, n_actions)), rng.normal(size=n_actions)

    def policy(states):
        logits = states @ w + b
        logits -= logits.max(axis=-1, keepdims=True)
        e = np.exp(logits)
        return e / e.sum(axis=-1, keepdims=True)

    return policy


MAKERS = {"linear": linear_tanh, "mlp": two_layer}


@st.composite
def population(draw, size=3):
    """``size`` random policies, a random state batch, and a metric."""
    seed = draw(st.integers(0, 2**32 - 1))
    obs_dim = draw(st.integers(1, 6))
    act_dim = draw(st.integers(1, 4))
    n_states = draw(st.integers(1, 40))
    metric = draw(st.sampled_from(["l2", "l1", "tv"]))
    kind = draw(st.sampled_from(sorted(MAKERS)))
    rng = np.random.default_rng(seed)
    if metric == "tv":
        policies = [softmax_policy(rng, obs_dim, act_dim + 1) for _ in range(size)]
    else:
        policies = [MAKERS[kind](rng, obs_dim, act_dim) for _ in range(size)]
    states = rng.normal(scale=draw(st.sampled_from([0.1, 1.0, 5.0])), size=(n_states, obs_dim))
    return policies, states, metric


@SETTINGS
@given(population(size=3))
def test_population_distance_is_a_metric(pop):
    (a, b, c), states, metric = pop
    d_ab = population_distance(a, b, states, metric)
    d_ba = population_distance(b, a, states, metric)
    d_bc = population_distance(b, c, states, metric)
    d_ac = population_distance(a, c, states, metric)
    assert d_ab >= 0.0 and d_bc >= 0.0 and d_ac >= 0.0  # non-negative
    assert d_ab == pytest.approx(d_ba, abs=1e-12)  # symmetric
    assert population_distance(a, a, states, metric) == 0.0  # zero on identical policies
    assert d_ac <= d_ab + d_bc + TOL  # triangle inequality
    if metric == "tv":
        assert d_ab <= 2.0 + TOL  # sum |p - q| of two distributions is at most 2


@SETTINGS
@given(population(size=2))
def test_population_distance_is_the_mean_action_distance(pop):
    (a, b), states, metric = pop
    pa, pb = a(states), b(states)
    if metric == "l2":
        per_state = [float(np.sqrt(sum((x - y) ** 2 for x, y in zip(u, v)))) for u, v in zip(pa, pb)]
    else:
        per_state = [float(sum(abs(x - y) for x, y in zip(u, v))) for u, v in zip(pa, pb)]
    expected = sum(per_state) / len(per_state)
    assert population_distance(a, b, states, metric) == pytest.approx(expected, rel=1e-9, abs=1e-12)
    # precomputed actions are accepted in place of either policy
    assert population_distance(pa, b, states, metric) == pytest.approx(expected, rel=1e-9, abs=1e-12)
    assert population_distance(a, pb, states, metric) == pytest.approx(expected, rel=1e-9, abs=1e-12)


@SETTINGS
@given(population(size=4))
def test_uniqueness_matrix_with_shared_states(pop):
    policies, states, metric = pop
    mat = uniqueness_matrix(policies, states, metric)
    assert mat.shape == (4, 4)
    assert np.array_equal(np.diag(mat), np.zeros(4))
    np.testing.assert_allclose(mat, mat.T, atol=1e-12)
    assert (mat >= 0).all()
    for i in range(4):
        for j in range(4):
            if i != j:
                assert mat[i, j] == pytest.approx(population_distance(policies[i], policies[j], states, metric), abs=1e-12)
    # uniqueness = distance to the nearest peer
    assert uniqueness(policies[0], policies[1:], states, metric) == pytest.approx(mat[0, 1:].min(), abs=1e-12)


@SETTINGS
@given(population(size=3), st.integers(0, 2**32 - 1))
def test_uniqueness_matrix_with_per_policy_states(pop, seed):
    policies, states, metric = pop
    rng = np.random.default_rng(seed)
    batches = [states, rng.normal(size=(7, states.shape[1])), rng.normal(size=(3, states.shape[1]))]
    mat = uniqueness_matrix(policies, batches, metric)
    assert np.array_equal(np.diag(mat), np.zeros(3))
    for i in range(3):
        for j in range(3):
            if i != j:
                assert mat[i, j] == pytest.approx(population_distance(policies[i], policies[j], batches[i], metric), abs=1e-12)


def test_action_distance_values():
    a = np.array([[0.0, 0.0], [1.0, 1.0]])
    b = np.array([0.375, 0.5])
    np.testing.assert_array_equal(action_distance(a, b, "l2"), [0.625, np.sqrt(0.625**2 + 0.5**2)])
    np.testing.assert_array_equal(action_distance(a, b, "l1"), [0.875, 1.125])
    p, q = np.array([0.5, 0.5, 0.0]), np.array([0.25, 0.25, 0.5])
    assert tv_distance(p, q) == 1.0
    assert uniqueness(lambda s: s, [], np.zeros((2, 2))) == float("inf")


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: action_distance(np.zeros(2), np.zeros(2), "l3"), "unknown metric 'l3'"),
        (lambda: population_distance(lambda s: s, lambda s: s, np.zeros(3)), "non-empty \\(N, obs_dim\\)"),
        (lambda: population_distance(lambda s: s, lambda s: s, np.zeros((0, 3))), "non-empty"),
        (lambda: population_distance(np.zeros((4, 2)), lambda s: s, np.zeros((5, 2))), "4 precomputed actions for 5 states"),
        (lambda: uniqueness_matrix([lambda s: s] * 3, [np.zeros((2, 2))] * 2), "2 state batches for 3 policies"),
    ],
)
def test_distance_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()
