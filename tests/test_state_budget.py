"""benchmarks/state_budget.py: how long episodes would last under the state constraint's budget."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from helpers import load_script
from ipd_zoo import ConstraintSpec

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "state_budget.py"
PPO = ROOT / "benchmarks" / "data" / "repro" / "hopper-5x1m-ppo" / "Hopper-v5" / "ppo" / "population"


def _load():
    return load_script(SCRIPT)


def test_the_budget_is_spent_at_the_rate_the_margin_says():
    # One peer at a constant distance 0.5 with r0 = 0.75: the margin is -0.25 a step (exact in binary)
    # from tS = 0 on, so a bound of 1 is spent on the fourth step (t = 3) and a bound of 3 on the
    # twelfth; a learner at 1.0 banks +0.25 a step and keeps the whole episode.
    kept = _load().kept_fraction
    close, far = [np.full((100, 1), 0.5)], [np.full((100, 1), 1.0)]
    assert kept(close, ConstraintSpec(threshold=0.75, bound=1.0, start_step=0, metric="state")) == 0.04
    assert kept(close, ConstraintSpec(threshold=0.75, bound=3.0, start_step=0, metric="state")) == 0.12
    assert kept(far, ConstraintSpec(threshold=0.75, bound=0.1, start_step=0, metric="state")) == 1.0
    # the nearest peer counts: a second, closer peer ends it as if alone
    both = [np.concatenate([np.full((100, 1), 1.0), np.full((100, 1), 0.5)], axis=1)]
    assert kept(both, ConstraintSpec(threshold=0.75, bound=1.0, start_step=0, metric="state")) == 0.04


@pytest.mark.slow
def test_it_replays_a_store_against_itself_leaving_each_member_out():
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--peers", str(PPO), "--learners", str(PPO), "--episodes", "1",
         "--thresholds", "0.7", "--bounds", "0.1", "100"],
        capture_output=True, text=True, cwd=ROOT, timeout=600,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("(4 peers)") == 5  # every member judged by the other four
    rows = [line for line in done.stdout.splitlines() if line.startswith("| 0.7 |")]
    assert len(rows) == 2
    # independent seeds are walled in at the shared start without a budget (episodes end at tS + 1)
    assert rows[0].startswith("| 0.7 | 0.1 | 0.02 [")


def test_noise_is_seeded_and_zero_noise_is_the_mean_action():
    noisy = _load().noisy

    def mean(obs):
        return np.zeros((len(obs), 3))

    assert noisy(mean, 0.0, 1) is mean
    a, b = noisy(mean, 0.5, 7), noisy(mean, 0.5, 7)
    obs = np.zeros((4, 11))
    first = a(obs)
    assert np.array_equal(first, b(obs)) and first.std() > 0.1 and not np.array_equal(first, a(obs))
    with pytest.raises(ValueError, match="--noise"):
        noisy(mean, -1.0, 0)


@pytest.mark.slow
def test_noisy_replays_fall_before_their_mean_actions_would():
    """PPO members with noise of std 0.67 on their actions (what state-IPD learners kept in training)
    fall long before the 1000 steps their mean actions hop for."""
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--peers", str(PPO), "--learners", str(PPO), "--episodes", "1",
         "--thresholds", "0.8", "--bounds", "100", "--noise", "0.67"],
        capture_output=True, text=True, cwd=ROOT, timeout=600,
    )
    assert done.returncode == 0, done.stderr
    lengths = [float(line.split("length ")[1].split(",")[0]) for line in done.stdout.splitlines() if "length " in line]
    assert len(lengths) == 5 and max(lengths) < 1000
    assert "actions with noise of std 0.67" in done.stdout
