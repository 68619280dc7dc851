"""The paper's measures on hand-made metrics: exact values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.evaluation.measures import (
    final_training_return,
    reached,
    relative_uniqueness,
    rolling_mean,
    selection_scores,
    success_rate,
    training_early_ratio,
)


def rows(*iterations):
    """(episodes, return_mean, length_mean, early_ratio) per iteration."""
    return [
        {"iteration": i + 1, "episodes": n, "episode_return_mean": r, "episode_length_mean": l, "early_ratio": e}
        for i, (n, r, l, e) in enumerate(iterations)
    ]


def test_selection_window_pools_iterations_until_it_holds_enough_episodes_and_steps():
    metrics = rows(
        (1, 5000.0, 1000.0, 0.0),  # one lucky episode: never scored alone
        (2, 100.0, 100.0, 0.5),
        (0, "", "", ""),  # no episode finished
        (8, 200.0, 150.0, 0.25),
        (10, 300.0, 250.0, 0.0),
    )
    scores = selection_scores(metrics, min_steps=2048, min_episodes=10)
    assert [s.iteration for s in scores] == [4, 5]
    it4, it5 = scores
    # iteration 4 pools 4, 3, 2: 10 episodes, 8*150 + 2*100 = 1400 steps < 2048 -> also pools 1
    assert (it4.first_iteration, it4.episodes, it4.steps) == (1, 11, 2400.0)
    assert it4.mean_return == pytest.approx((8 * 200 + 2 * 100 + 5000) / 11)
    assert it4.early_ratio == pytest.approx((8 * 0.25 + 2 * 0.5) / 11)
    assert it4.score == pytest.approx(it4.mean_return * (1 - it4.early_ratio))
    # iteration 5 alone: 10 episodes, 2500 steps
    assert (it5.first_iteration, it5.episodes, it5.steps, it5.score) == (5, 10, 2500.0, 300.0)
    assert selection_scores(metrics, min_steps=0, min_episodes=1)[0].score == 5000.0  # the old, per-iteration rule
    with pytest.raises(ValueError, match="min_episodes"):
        selection_scores(metrics, min_episodes=0)


def test_rolling_mean_and_final_return():
    np.testing.assert_allclose(rolling_mean([1, 2, 3, 4, 5, 6], 5), [1, 1.5, 2, 2.5, 3, 4])
    out = rolling_mean([math.nan, 2, math.nan, 4], 2)
    assert math.isnan(out[0]) and out[1:].tolist() == [2, 2, 3]
    member = rows(*[(1, r, 10, 0) for r in (10, 20, 30, 40, 50, 60)])
    assert final_training_return(member) == 40.0  # mean of 20..60
    with pytest.raises(ValueError, match="no training episode"):
        final_training_return(rows((0, "", "", "")))


def test_success_rate_against_the_ppo_populations_final_return():
    ppo = [rows(*[(1, r, 10, 0) for r in (100, 100, 100, 100, 100)]), rows(*[(1, r, 10, 0) for r in (300,) * 5])]
    good = rows(*[(1, r, 10, 0) for r in (0, 0, 0, 1000, 1000, 1000, 0, 0)])  # rolling mean peaks at 600
    spike = rows(*[(1, r, 10, 0) for r in (0, 0, 0, 0, 900, 0, 0, 0)])  # one iteration at 900: rolling 180
    rate, flags, bar = success_rate([good, spike], ppo)
    assert bar == 200.0 and flags == [True, False] and rate == 0.5
    assert reached(spike, 180.0) and not reached(spike, 180.1)


def test_relative_uniqueness_and_training_early_ratio():
    assert relative_uniqueness(3.0, 1.5) == 2.0
    with pytest.raises(ValueError, match="must be > 0"):
        relative_uniqueness(1.0, 0.0)
    member = rows((4, 1, 1, 0.5), (0, "", "", ""), (6, 1, 1, 0.0))
    assert training_early_ratio(member) == pytest.approx(2 / 10)
    assert math.isnan(training_early_ratio(rows((0, "", "", ""))))


def test_a_partial_window_covers_what_there_is():
    from agents.evaluation.measures import window_score

    metrics = rows((2, 100.0, 50.0, 0.5), (0, "", "", ""), (1, 400.0, 100.0, 0.0))
    assert window_score(metrics, 2) is None  # 3 episodes, 200 steps: not enough
    partial = window_score(metrics, 2, partial=True)
    assert (partial.episodes, partial.steps, partial.first_iteration) == (3, 200.0, 1)
    assert partial.mean_return == 200.0 and partial.early_ratio == pytest.approx(1 / 3)
    assert window_score(rows((0, "", "", "")), 0, partial=True) is None


# ---------------------------------------------------------------------------------------- issue 16: both forms
def test_final_training_performance_is_the_last_hundred_episodes_episode_weighted():
    from agents.evaluation.measures import final_training_performance

    member = rows((50, 10.0, 10, 0), (60, 100.0, 10, 0), (0, "", "", ""), (70, 200.0, 10, 0))
    # Trailing whole iterations until 100 episodes: 70 at 200 and 60 at 100 (130 episodes); not the 50 at 10.
    assert final_training_performance(member) == pytest.approx((70 * 200 + 60 * 100) / 130)
    assert final_training_performance(member, episodes=70) == 200.0
    assert final_training_performance(rows((3, 5.0, 1, 0))) == 5.0  # fewer than 100 finished: all of them
    with pytest.raises(ValueError, match="no training episode"):
        final_training_performance(rows((0, "", "", "")))


def test_official_success_needs_the_bar_and_an_early_ratio_below_a_tenth():
    from agents.evaluation.measures import last_iteration, official_success

    ppo = [rows((100, 100.0, 10, 0)), rows((100, 300.0, 10, 0))]  # bar: (100 + 300) / 2 = 200
    above = rows((10, 0.0, 10, 0.0), (10, 250.0, 10, 0.05))
    early = rows((10, 250.0, 10, 0.2))  # beats the bar but the constraint ended 20 % of its episodes
    below = rows((10, 199.0, 10, 0.0), (0, "", "", ""))  # its last iteration with an episode is 199
    rate, flags, bar = official_success([above, early, below], ppo)
    assert bar == 200.0 and flags == [True, False, False] and rate == pytest.approx(1 / 3)
    assert last_iteration(below) == (199.0, 0.0)


def test_a_logged_would_be_early_ratio_replaces_wsr_and_tnbs_zero():
    from agents.evaluation.measures import last_iteration, official_success, training_early_ratio_would_be

    member = rows((10, 250.0, 10, 0.0), (10, 250.0, 10, 0.0))
    member[0]["would_be_early_ratio"], member[1]["would_be_early_ratio"] = 0.5, 0.3
    assert last_iteration(member) == (250.0, 0.3)
    assert training_early_ratio_would_be(member) == pytest.approx(0.4)
    assert official_success([member], [rows((100, 200.0, 10, 0))])[1] == [False]
    assert training_early_ratio_would_be(rows((10, 250.0, 10, 0.0))) is None  # no such column: nothing to report
