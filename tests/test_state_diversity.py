"""benchmarks/state_diversity.py: several stores' min-form state diversity in one reference's state space."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "state_diversity.py"
REPRO = ROOT / "benchmarks" / "data" / "repro"


@pytest.mark.slow
def test_the_reference_is_1_and_another_store_gets_a_ratio_with_its_interval():
    ppo = REPRO / "hopper-5x1m-ppo" / "Hopper-v5" / "ppo" / "population"
    probes = REPRO / "hopper-state-budget-probes" / "r0=0.8,b=100" / "Hopper-v5" / "ipd" / "population"
    done = subprocess.run([sys.executable, str(SCRIPT), str(ppo), str(probes), "--episodes", "1"],
                          capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [line.split(" | ") for line in done.stdout.splitlines() if line.startswith(f"| {REPRO}")]
    assert [len(r[1].split()) for r in rows] == [5, 3] and rows[0][3] == "1 |"
    mean = np.mean([float(v) for v in rows[1][1].split()])
    assert rows[1][2] == f"{mean:.3f}" and "[" in rows[1][3]


def test_a_store_of_one_member_has_no_nearest_member():
    sys.path.insert(0, str(SCRIPT.parent))
    from state_diversity import nearest_distances

    with pytest.raises(ValueError, match="at least 2 members"):
        nearest_distances([np.zeros((4, 11))], None)
