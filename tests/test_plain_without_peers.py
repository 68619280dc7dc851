"""A member with nothing to be novel against trains as plain PPO whatever the method, and the
methods whose constraint is only measured log the share of episodes it would have ended."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from agents.training import train_population
from helpers import small_population_config

#: Columns that measure time, not results.
TIMING = {"sps", "sample_time_s", "update_time_s"}


def _rows(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(fh)]


def _train(out: Path, method: str, **overrides) -> list[dict[str, str]]:
    settings = dict(members=1, timesteps=3 * 256, num_envs=2, num_steps=128, eval_episodes=1,
                    ppo={"num_minibatches": 2, "update_epochs": 2})
    train_population(small_population_config(out, method=method, **{**settings, **overrides}), log=lambda _: None)
    return _rows(out)


@pytest.fixture(scope="module")
def ppo_rows(tmp_path_factory) -> list[dict[str, str]]:
    return _train(tmp_path_factory.mktemp("ppo") / "run", "ppo", seed=3)


@pytest.mark.parametrize("method", ["ipd", "wsr", "tnb"])
def test_a_member_without_peers_is_plain_ppo_row_for_row(tmp_path, ppo_rows, method):
    rows = _train(tmp_path / method, method, seed=3)
    assert len(rows) == len(ppo_rows) == 3
    for iteration, (mine, theirs) in enumerate(zip(rows, ppo_rows), start=1):
        assert mine == theirs, f"{method} iteration {iteration}"


def test_wsr_logs_the_early_ratio_the_constraint_would_have_had(tmp_path):
    # r0 far above any uniqueness: from the start step on the rule fires in every episode of member 1.
    settings = dict(members=2, timesteps=2 * 256, num_envs=2, num_steps=128, eval_episodes=1, threshold=50.0,
                    start_step=5, ppo={"num_minibatches": 2, "update_epochs": 2})
    wsr = [r for r in _train(tmp_path / "wsr", "wsr", **settings) if r["member"] == "1" and r["episodes"] != "0"]
    assert wsr, "member 1 finished no episode"
    assert all(float(r["early_ratio"]) == 0.0 for r in wsr)  # WSR never ends an episode by the constraint
    assert all(float(r["would_be_early_ratio"]) > 0.5 for r in wsr)
    ipd = [r for r in _train(tmp_path / "ipd", "ipd", **settings) if r["member"] == "1" and r["episodes"] != "0"]
    assert ipd and all(r["would_be_early_ratio"] == r["early_ratio"] for r in ipd)
    assert all(float(r["early_ratio"]) > 0.5 for r in ipd)
    # and member 0 (no peers) has nothing to violate
    first = [r for r in _rows(tmp_path / "wsr") if r["member"] == "0" and r["episodes"] != "0"]
    assert first and all(float(r["would_be_early_ratio"]) == 0.0 for r in first)
