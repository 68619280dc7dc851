"""benchmarks/own_constraint.py on committed populations: kept members replayed under their own
constraint, the peers they trained against found through the archives when their recorded paths
are not on this machine."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "own_constraint.py"
REPRO = ROOT / "benchmarks" / "data" / "repro"


def _rows(*stores: Path, episodes: int = 1) -> list[str]:
    done = subprocess.run([sys.executable, str(SCRIPT), *map(str, stores), "--episodes", str(episodes)],
                          capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    return [line for line in done.stdout.splitlines() if line.startswith(f"| {REPRO}")]


@pytest.mark.slow
def test_run_12s_members_0_2_4_are_ended_by_their_own_constraint_and_1_3_never():
    """The headline of run 13: on the plain task members 0, 2 and 4 return 3391, 3183 and 3252; with
    their peers watching, under the constraint they trained under, their mean action is cut."""
    store = REPRO / "hopper-state-budget" / "r0=0.8,b=100,new-defaults" / "Hopper-v5" / "ipd" / "population"
    (row,) = _rows(store)
    cells = dict(cell.strip().split(" ", 1) for cell in row.split(" | ")[5].split(";"))
    assert [cells[f"m{i}"].endswith("(100%)") for i in range(5)] == [True, False, True, False, True]
    assert cells["m0"].startswith("3391 / ") and row.endswith("| 2 of 5 |")


def test_a_store_whose_peers_cannot_be_found_is_one_row_saying_so(tmp_path):
    done = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / "nowhere")], capture_output=True,
                          text=True, cwd=ROOT, timeout=300)
    assert done.returncode == 0 and "not replayed" in done.stdout
