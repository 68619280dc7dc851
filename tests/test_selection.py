"""Checkpoint selection over a window of whole episodes, the auto threshold, and what summary.json says of both."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from agents import train_population
from agents.evaluation.measures import training_early_ratio
from agents.training.selection import BestIteration
from agents.training.thresholds import nearest_neighbour_quantile
from helpers import small_population_config


def _row(iteration, episodes, ret, length=100.0, early=0.0):
    return {"iteration": iteration, "episodes": episodes, "episode_return_mean": ret,
            "episode_length_mean": length, "early_ratio": early}


def test_a_lucky_iteration_does_not_pick_the_checkpoint():
    """Iteration 2 has one 2000-return episode; iterations 3-4 are steadily good. The old rule
    (best single iteration) kept 2; the window rule keeps 4."""
    best = BestIteration(min_steps=1000, min_episodes=10)
    frozen = []
    rows = [_row(1, 10, 100.0), _row(2, 1, 2000.0), _row(3, 10, 300.0), _row(4, 12, 400.0)]
    for r in rows:
        best.offer(r, lambda: frozen.append(r["iteration"]) or r["iteration"])
    assert best.best["iteration"] == 4 and frozen == [1, 2, 3, 4]
    window = best.best["window"]
    assert (window["episodes"], window["first_iteration"], window["score"]) == (12, 4, 400.0)
    # iteration 2's window pooled 2 and 1: (2000 + 10 * 100) / 11 = 272.7, not 2000
    saved = BestIteration(best.state(), min_steps=1000, min_episodes=10)  # a checkpoint round trip
    assert saved.best == best.best and saved.recent == best.recent
    policy, chosen = saved.choose("best", last_policy="last")
    assert policy == 4 and chosen["iteration"] == 4
    assert saved.choose("last", last_policy="last") == ("last", None)


def test_a_run_too_short_for_a_window_keeps_the_last_policy():
    best = BestIteration(min_steps=2048, min_episodes=10)
    assert best.offer(_row(1, 3, 50.0), lambda: pytest.fail("nothing to freeze")) is None
    assert best.choose("best", last_policy="last") == ("last", None)
    assert best.window(partial=True).episodes == 3


def test_auto_threshold_is_a_quantile_of_nearest_neighbour_uniqueness():
    matrix = np.array([[0.0, 1.0, 4.0], [2.0, 0.0, 3.0], [5.0, 6.0, 0.0]])  # nearest: 1, 2, 5
    assert nearest_neighbour_quantile(matrix, 0.0) == 1.0
    assert nearest_neighbour_quantile(matrix, 0.5) == 2.0
    assert nearest_neighbour_quantile(matrix, 0.25) == 1.5
    with pytest.raises(ValueError, match="at least 2 members"):
        nearest_neighbour_quantile(np.zeros((1, 1)))


@pytest.mark.slow
def test_summary_reports_the_selection_window_and_the_training_early_ratio(tmp_path):
    out = tmp_path / "run"
    cfg = small_population_config(out, timesteps=4096, threshold=0.9, select_min_steps=1024, select_min_episodes=5)
    summary = train_population(cfg, log=lambda _: None)
    with open(out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    m0, m1 = summary["members"]
    for member in (m0, m1):
        mine = [r for r in rows if int(r["member"]) == member["index"]]
        assert member["early_ratio_training"] == pytest.approx(training_early_ratio(mine), abs=1e-5)
        assert member["selection_episodes"] >= 5
    assert m0["uniqueness_to_peers"] is None and m0["num_peers"] == 0  # the first member has no peers
    assert m1["num_peers"] == 1 and m1["early_ratio_training"] > 0  # the constraint acted on member 1
    # Definition 2 with one peer: D^rho to member 0 on member 1's own states, as in the matrix
    assert m1["uniqueness_to_peers"] == pytest.approx(summary["uniqueness_matrix"][1][0], rel=1e-9)
    saved = json.loads((out / "summary.json").read_text())
    assert saved["members"][1]["selection_episodes"] == m1["selection_episodes"]


def test_a_checkpoint_keeps_the_best_policy_a_policy(tmp_path, make_mlp):
    """The selection's best policy survives save and load as a FrozenMLP (a resume that has no
    iteration left to train freezes it straight away)."""
    from agents.runs.checkpoints import MemberState, load_checkpoint, save_checkpoint
    from ipd_zoo import FrozenMLP, make_vector_task
    from agents import PPO, PPOConfig

    envs = make_vector_task("Hopper-v5", 2)
    try:
        ppo = PPO(envs, PPOConfig(num_envs=2, num_steps=64, num_minibatches=2), total_timesteps=256)
        best = BestIteration(min_steps=0, min_episodes=1)
        best.offer(_row(1, 3, 10.0), lambda: make_mlp(0, 11, 3))
        state = MemberState(selection=best.state(), episodes=3, early_episodes=1.0, wall_time_s=2.0)
        save_checkpoint(tmp_path / "m.pt", ppo, state)
        loaded = load_checkpoint(tmp_path / "m.pt", ppo)
    finally:
        envs.close()
    policy, chosen = BestIteration(loaded.selection).choose("best", last_policy=None)
    assert isinstance(policy, FrozenMLP) and chosen["iteration"] == 1
    assert (loaded.episodes, loaded.early_episodes, loaded.wall_time_s) == (3, 1.0, 2.0)


def test_a_checkpoint_with_the_policy_flattened_to_a_dict_is_repaired(tmp_path, make_mlp):
    """Checkpoints of the one day when save_checkpoint deep-copied the policy into a dict still resume."""
    import dataclasses

    import torch

    from agents.runs.checkpoints import load_checkpoint
    from ipd_zoo import FrozenMLP, make_vector_task
    from agents import PPO, PPOConfig

    envs = make_vector_task("Hopper-v5", 2)
    try:
        ppo = PPO(envs, PPOConfig(num_envs=2, num_steps=64, num_minibatches=2), total_timesteps=256)
        mlp = make_mlp(0, 11, 3)
        best = {"score": 1.0, "policy": dataclasses.asdict(mlp), "iteration": 1, "metrics": {}, "window": {}}
        torch.save({"ppo": ppo.state_dict(), "selection": {"best": best, "recent": []}, "episodes": 1,
                    "early_episodes": 0.0, "wall_time_s": 1.0}, tmp_path / "old.pt")
        loaded = load_checkpoint(tmp_path / "old.pt", ppo)
    finally:
        envs.close()
    policy = loaded.selection["best"]["policy"]
    obs = np.random.default_rng(0).normal(size=(5, 11))
    assert isinstance(policy, FrozenMLP) and np.array_equal(policy(obs), mlp(obs))


def _evaluated(returns: dict[int, float], **kw) -> tuple[BestIteration, list[int]]:
    """A ``--select eval`` rule whose 'evaluation' of policy ``i`` returns ``returns[i]``."""
    from agents.training.selection import BestEvaluated

    seen: list[int] = []

    def evaluate(policy):
        seen.append(policy)
        return returns[policy]

    settings = dict(every=2, start=3, last=8, min_steps=0, min_episodes=1)
    settings.update(kw)
    return BestEvaluated(evaluate=evaluate, **settings), seen


def test_eval_selection_keeps_the_iteration_whose_mean_action_does_best():
    """Training returns rise to the end; the mean action is best at iteration 5. The training score
    keeps 8, the evaluation keeps 5; only iterations 3, 5, 7 (every 2 from 3) and 8 (the last) are played."""
    eval_returns = {3: 400.0, 5: 1500.0, 7: 260.0, 8: 270.0}
    best, seen = _evaluated(eval_returns)
    for i in range(1, 9):
        best.offer(_row(i, 10, 100.0 * i), lambda i=i: i)
    assert seen == [3, 5, 7, 8]
    policy, chosen = best.choose("eval", last_policy="last")
    assert policy == 5 and chosen["eval_return"] == 1500.0 and chosen["score"] == 1500.0
    assert chosen["window"]["mean_return"] == 500.0  # the training window it was picked beside
    by_training = BestIteration(min_steps=0, min_episodes=1)
    for i in range(1, 9):
        by_training.offer(_row(i, 10, 100.0 * i), lambda i=i: i)
    assert by_training.choose("best", last_policy="last")[0] == 8


def test_eval_selection_discounts_a_policy_the_constraint_keeps_ending():
    """Score = evaluation return x (1 - the training window's early ratio), the official score's form."""
    best, _ = _evaluated({3: 1000.0, 5: 900.0, 7: 10.0, 8: 10.0})
    for i, early in zip(range(1, 9), (0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0)):
        best.offer(_row(i, 10, 100.0, early=early), lambda i=i: i)
    policy, chosen = best.choose("eval", last_policy="last")
    assert policy == 5 and chosen["score"] == 900.0  # iteration 3 scored 1000 x 0.5


def test_eval_selection_resumes_from_its_state_and_always_plays_the_last_iteration():
    from agents.training.selection import BestEvaluated

    returns = {3: 100.0, 5: 300.0, 7: 200.0, 8: 250.0}
    first, _ = _evaluated(returns)
    for i in range(1, 6):
        first.offer(_row(i, 10, 50.0), lambda i=i: i)
    resumed, seen = _evaluated(returns)
    resumed = BestEvaluated(first.state(), evaluate=resumed.evaluate, every=2, start=3, last=8,
                            min_steps=0, min_episodes=1)
    for i in range(6, 9):
        resumed.offer(_row(i, 10, 50.0), lambda i=i: i)
    assert seen == [7, 8] and resumed.choose("eval", "last")[0] == 5
    assert [i for i in range(1, 12) if BestEvaluated(evaluate=float, every=4, start=0, last=11).due(i)] == [1, 5, 9, 11]
    with pytest.raises(ValueError, match="every"):
        BestEvaluated(evaluate=float, every=0, start=1, last=2)


def test_eval_selection_config_is_checked():
    from agents.training.config import PopulationConfig

    with pytest.raises(ValueError, match="--select-from"):
        small_population_config("unused", select="eval", select_from=1.5).validate()
    with pytest.raises(ValueError, match="--select-every"):
        small_population_config("unused", select="eval", select_every=0).validate()
    with pytest.raises(ValueError, match="--select must be one of best, eval, last"):
        small_population_config("unused", select="mean").validate()
    saved = PopulationConfig.from_saved({"env": "Hopper-v5"})  # a run_config.json from before --select eval
    assert (saved["select_every"], saved["select_from"], saved["select_episodes"]) == (5, 0.5, 3)
    assert (saved["select"], saved["hidden"]) == ("best", (64, 64))  # that day's defaults (LEGACY_RUN_DEFAULTS)


@pytest.mark.slow
def test_eval_selection_trains_the_same_rows_and_records_its_pick(tmp_path):
    """--select eval only adds evaluations beside training: metrics.csv is --select best's row for row
    (but the clock), and each member records the evaluation return it was picked on."""
    common = dict(method="ppo", members=1, timesteps=6 * 1024, num_steps=256, select_min_steps=0,
                  select_min_episodes=1)
    best = train_population(small_population_config(tmp_path / "best", select="best", **common), log=lambda _: None)
    picked = train_population(small_population_config(tmp_path / "eval", select="eval", select_every=2,
                                                      select_from=0.0, select_episodes=2, **common),
                              log=lambda _: None)

    def rows(run):
        with open(tmp_path / run / "metrics.csv", newline="") as fh:
            return [{k: v for k, v in r.items() if k != "sps"} for r in csv.DictReader(fh)]

    assert rows("best") == rows("eval") and len(rows("eval")) == 6
    member = picked["members"][0]
    assert member["selected"] == "eval" and member["selected_iteration"] in (1, 3, 5, 6)  # every 2 from 1, and the last
    assert member["selection_eval_return"] == pytest.approx(member["selection_score"])  # PPO: no early ends
    assert best["members"][0]["selection_eval_return"] is None


@pytest.mark.slow
def test_compare_selections_records_what_each_rule_would_have_kept_on_the_same_episodes(tmp_path):
    """Training is the same under both rules, and so are the final evaluation's episodes: the
    `eval` run's figure for `best` is the `best` run's own return, to the bit, and both agree on `last`."""
    common = dict(method="ppo", members=1, timesteps=6 * 1024, num_steps=256, select_min_steps=0,
                  select_min_episodes=1, compare_selections=True)
    best = train_population(small_population_config(tmp_path / "best", select="best", **common), log=lambda _: None)
    picked = train_population(small_population_config(tmp_path / "eval", select="eval", select_every=2,
                                                      select_from=0.0, select_episodes=2, **common),
                              log=lambda _: None)
    by_best, by_eval = best["members"][0], picked["members"][0]
    assert set(by_best["eval_return_by_select"]) == {"best", "last"}  # no evaluations ran: no `eval`
    assert set(by_eval["eval_return_by_select"]) == {"best", "eval", "last"}
    assert by_best["eval_return_by_select"]["best"] == by_best["eval_return_mean"]
    assert by_eval["eval_return_by_select"]["eval"] == by_eval["eval_return_mean"]
    assert by_eval["eval_return_by_select"]["best"] == by_best["eval_return_mean"]
    assert by_eval["eval_return_by_select"]["last"] == by_best["eval_return_by_select"]["last"]
    plain = train_population(small_population_config(tmp_path / "plain", **{**common, "compare_selections": False}),
                             log=lambda _: None)
    assert plain["members"][0]["eval_return_by_select"] is None


@pytest.mark.slow
def test_an_eval_run_killed_mid_training_keeps_its_best_across_the_resume(tmp_path, monkeypatch):
    """Killed after iteration 3 of 6 (checkpoints every iteration), the run resumes with the best
    evaluated before the kill (iterations 1 and 3) and evaluates on at 5 and 6. (A resumed member is
    not bit-identical to an uninterrupted one: the envs restart their episodes.)"""
    import torch

    from agents import PPO

    settings = dict(method="ppo", members=1, timesteps=6 * 1024, num_steps=256, select="eval", select_every=2,
                    select_from=0.0, select_episodes=2)
    calls = {"n": 0}
    original = PPO.train_iteration

    def crashing(self):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(PPO, "train_iteration", crashing)
    with pytest.raises(KeyboardInterrupt):
        train_population(small_population_config(tmp_path, **settings), log=lambda _: None)
    saved = torch.load(tmp_path / "checkpoints" / "member_000.pt", weights_only=False)["selection"]["best"]
    assert saved["iteration"] in (1, 3) and saved["eval_return"] > 0
    monkeypatch.setattr(PPO, "train_iteration", original)
    played = []
    from agents.training import selection

    offer = selection.BestEvaluated.offer

    def spying(self, metrics, freeze):
        if self.due(int(metrics["iteration"])):
            played.append(int(metrics["iteration"]))
        return offer(self, metrics, freeze)

    monkeypatch.setattr(selection.BestEvaluated, "offer", spying)
    logs: list[str] = []
    member = train_population(small_population_config(tmp_path, **settings), log=logs.append)["members"][0]
    assert any("resuming at iteration 3/6" in line for line in logs) and played == [5, 6]
    assert member["selection_eval_return"] >= saved["eval_return"]  # the saved best is still in the running
    if member["selected_iteration"] == saved["iteration"]:
        assert member["selection_eval_return"] == saved["eval_return"]
    assert member["selection_time_s"] > 0


def test_eval_selection_under_the_constraint_scores_by_the_episodes_own_early_ratio():
    """An evaluation that returns ``(return, early ratio)`` (played with the peers, under the constraint)
    is discounted by its own early ratio, not the training window's; an all-cut tie keeps the longest."""
    played = {3: (1000.0, 1.0), 5: (800.0, 0.0), 7: (900.0, 1 / 3), 8: (100.0, 0.0)}
    best, _ = _evaluated(played)
    for i in range(1, 9):  # a training window with every episode ended: ignored here
        best.offer(_row(i, 10, 100.0, early=1.0), lambda i=i: i)
    policy, chosen = best.choose("eval", last_policy="last")
    assert policy == 5 and chosen["score"] == 800.0 and chosen["eval_early_ratio"] == 0.0
    cut, _ = _evaluated({3: (300.0, 1.0), 5: (700.0, 1.0), 7: (500.0, 1.0), 8: (200.0, 1.0)})
    for i in range(1, 9):
        cut.offer(_row(i, 10, 100.0), lambda i=i: i)
    policy, chosen = cut.choose("eval", last_policy="last")
    assert policy == 5 and chosen["score"] == 0.0 and chosen["eval_return"] == 700.0


def test_evaluate_under_constraint_cuts_a_copy_of_a_peer_and_no_one_at_r0_zero(make_mlp):
    """The peer itself as the learner, compared by its actions, is ended at the start step every
    time; with r0 = 0 nothing is ended and the returns are the plain task's, to the bit."""
    from agents.evaluation.rollouts import evaluate_policy, evaluate_under_constraint
    from ipd_zoo import ConstraintSpec

    peer = make_mlp(obs_dim=11, act_dim=3, seed=3)
    returns, cut = evaluate_under_constraint(peer, "Hopper-v5", [peer], ConstraintSpec(threshold=0.5, start_step=5),
                                             episodes=3, seed=7)
    assert cut.all()
    free, never = evaluate_under_constraint(make_mlp(obs_dim=11, act_dim=3, seed=4), "Hopper-v5", [peer],
                                            ConstraintSpec(threshold=0.0), episodes=3, seed=7)
    plain = evaluate_policy(make_mlp(obs_dim=11, act_dim=3, seed=4), "Hopper-v5", 3, seed=7)
    assert not never.any() and np.array_equal(free, plain.returns)


def test_select_under_constraint_is_a_setting_old_runs_read_as_off():
    from agents.training.config import PopulationConfig

    assert PopulationConfig.from_saved({"env": "Hopper-v5"})["select_under_constraint"] is False
    assert small_population_config("unused", select="eval", select_under_constraint=True).validate()
    with pytest.raises(ValueError, match="--select-under-constraint .* needs --select eval, got --select best"):
        small_population_config("unused", select="best", select_under_constraint=True).validate()


@pytest.mark.slow
def test_select_under_constraint_trains_the_same_rows_and_judges_the_mean_action_with_the_peers(tmp_path):
    """The flag changes which checkpoint is kept, never training: metrics.csv is the plain --select
    eval run's row for row (but the clock). The member with a peer records the share of its
    selection episodes the constraint ended; the first member has no peer and plays the plain task."""
    common = dict(members=2, timesteps=4 * 1024, select="eval", select_every=1, select_from=0.0, select_episodes=2,
                  select_min_steps=0, select_min_episodes=1, threshold=0.5)
    plain = train_population(small_population_config(tmp_path / "plain", **common), log=lambda _: None)
    judged = train_population(small_population_config(tmp_path / "judged", select_under_constraint=True, **common),
                              log=lambda _: None)

    def rows(run):
        with open(tmp_path / run / "metrics.csv", newline="") as fh:
            return [{k: v for k, v in r.items() if k != "sps"} for r in csv.DictReader(fh)]

    assert rows("plain") == rows("judged")
    first, second = judged["members"]
    assert first["selection_eval_early_ratio"] is None and plain["members"][1]["selection_eval_early_ratio"] is None
    assert second["selection_eval_early_ratio"] in (0.0, 0.5, 1.0)
    assert second["selection_score"] == pytest.approx(
        second["selection_eval_return"] * (1 - second["selection_eval_early_ratio"]))
