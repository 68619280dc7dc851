"""The uniqueness figures are measured under the run's metric, not L2 whatever the run used:
``summary.json``'s matrix (and so the auto threshold) and ``ipd-evaluate``'s figures."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.evaluation import summarise
from agents.evaluation.rollouts import evaluate_policy
from agents.runs.member_record import recorded_constraint
from agents.training.thresholds import auto_threshold, nearest_neighbour_quantile
from ipd_zoo import ConstraintSpec, Population, uniqueness_matrix

ROOT = Path(__file__).resolve().parents[1]
TASK = "Hopper-v5"


@pytest.fixture
def l1_store(tmp_path, make_mlp) -> Population:
    """Three random Hopper policies that trained (so their records say) under the L1 metric."""
    store = Population(tmp_path / "run" / "population", task=TASK, create=True)
    spec = ConstraintSpec(threshold=0.6, metric="l1").to_dict()
    for seed in range(3):
        store.freeze(make_mlp(seed, 11, 3, hidden=(8,)), metadata={"constraint_spec": spec, "seed": seed})
    return store


def test_summary_matrix_is_measured_under_the_runs_metric(l1_store):
    members = l1_store.members()
    states = [np.random.default_rng(i).normal(size=(50, 11)) for i in range(3)]
    summary = summarise(l1_store, env=TASK, method="ipd", threshold=0.6, config={}, eval_episodes=1,
                        visited_states=lambda m: states[m.index], default_seed=lambda i: i, gait_episodes=0,
                        metric="l1")
    policies = [m.policy for m in members]
    l1, l2 = uniqueness_matrix(policies, states, metric="l1"), uniqueness_matrix(policies, states, metric="l2")
    assert np.allclose(summary["uniqueness_matrix"], l1) and not np.allclose(l1, l2)


def test_auto_threshold_is_measured_under_the_runs_metric(l1_store):
    policies = [m.policy for m in l1_store.members()]
    states = [evaluate_policy(p, TASK, 1, seed=i).states for i, p in enumerate(policies)]
    expected = nearest_neighbour_quantile(uniqueness_matrix(policies, states, metric="l1"))
    assert auto_threshold(l1_store, TASK, episodes=1, metric="l1") == pytest.approx(expected)


def test_evaluate_uses_the_metric_the_members_trained_with(l1_store, tmp_path):
    out = tmp_path / "figures.json"
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate_population.py"), str(l1_store.path),
                           "--reference", str(l1_store.path), "--episodes", "1", "--seed", "0", "--json", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    figures = json.loads(out.read_text())
    assert figures["metric"] == "l1" and "metric l1" in done.stdout
    policies = [m.policy for m in l1_store.members()]
    states = [evaluate_policy(p, TASK, 1, seed=i).states for i, p in enumerate(policies)]
    l1 = uniqueness_matrix(policies, states, metric="l1")
    assert [m["uniqueness_min"] for m in figures["members"]] == pytest.approx(
        [min(l1[i, j] for j in range(3) if j != i) for i in range(3)])


def test_members_with_different_metrics_are_one_line(l1_store, tmp_path):
    l1_store.freeze(l1_store[0].policy, metadata={"constraint_spec": ConstraintSpec(metric="l2").to_dict()})
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "evaluate_population.py"), str(l1_store.path)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    assert "trained under different metrics (l1, l2): choose one with --metric" in done.stderr


def test_the_recorded_constraint_is_every_spec_field_but_r0_and_enforcement(l1_store):
    settings = recorded_constraint(l1_store[0])
    names = {f.name for f in dataclasses.fields(ConstraintSpec)}
    assert set(settings) == names - {"threshold", "enforce"} and settings["metric"] == "l1"
    assert ConstraintSpec(threshold=0.3, **settings).metric == "l1"
