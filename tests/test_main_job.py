"""``scripts/main.sh`` end to end, shrunk to two members of one iteration: it sets up (nothing to
install where the tests' set-up ran), trains with the job's settings, prints the members' table
and films them (or says why it cannot), and records the settings it trained with."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_main_job_trains_reports_and_films(tmp_path):
    out = tmp_path / "run"
    env = {**os.environ, "OUT": str(out), "RETRY_BELOW": "none"}  # a one-iteration member misses any bar
    done = subprocess.run(
        ["bash", "scripts/main.sh", "--members", "2", "--timesteps", "2048", "--no-progress", "--cores", "1"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "IPD population on Hopper-v5 (threshold r0 = 0.5)" in done.stdout
    assert "gaits:" in done.stdout or "could not film the members" in done.stderr
    config = json.loads((out / "run_config.json").read_text())
    assert config["select"] == "eval" and list(config["hidden"]) == [128, 128]
    assert list(config["ppo_resolved"]["critic_hidden"]) == [128, 128]
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["members"]) == 2
