"""benchmarks/gait_diversity.py: gait uniqueness from a report's members.csv, as ipd-report computes it."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "gait_diversity.py"
NAMES = ("contact_foot_geom", "torso_height", "torso_pitch", "forward_velocity", "stride_frequency")


def _write(report: Path, rows: list[tuple[str, tuple[float, ...]]]) -> None:
    report.mkdir()
    with open(report / "members.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["task", "method", "member", *NAMES])
        for k, (method, values) in enumerate(rows):
            writer.writerow(["Hopper-v5", method, k, *values])


def test_nearest_gait_distances_and_the_ratio_to_ppo(tmp_path, monkeypatch):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(6, 5))
    methods = ["ppo"] * 3 + ["ipd"] * 3
    _write(tmp_path / "r", [(m, tuple(v)) for m, v in zip(methods, x)])
    monkeypatch.syspath_prepend(str(SCRIPT.parent))
    from gait_diversity import report_rows

    ppo, ipd = report_rows(tmp_path / "r")
    z = x / x.std(axis=0)
    d = np.sqrt(((z[:, None] - z[None]) ** 2).sum(-1))
    for row, rows in ((ppo, [0, 1, 2]), (ipd, [3, 4, 5])):
        expected = [min(d[i, j] for j in rows if j != i) for i in rows]
        assert np.allclose(row.nearest, expected, rtol=1e-12, atol=0)
    assert ppo.method == "ppo" and ppo.ratio is None
    assert ipd.ratio.estimate == pytest.approx(ipd.nearest.mean() / ppo.nearest.mean(), rel=1e-12)
    assert ipd.ratio.low <= ipd.ratio.estimate <= ipd.ratio.high and ipd.verdict in ("above", "below", "indistinguishable")


def test_a_report_without_descriptors_is_refused_by_name(tmp_path):
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "members.csv").write_text("task,method,member\nHopper-v5,ppo,0\nHopper-v5,ppo,1\n")
    done = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / "old")], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode != 0 and "no gait descriptors contact_foot_geom" in done.stderr


def test_a_task_without_gait_descriptors_is_skipped_and_the_others_reported(tmp_path):
    report = tmp_path / "mixed"
    report.mkdir()
    rows = [["CartPole-v1", "ppo", 0, *[""] * 5], ["CartPole-v1", "ppo", 1, *[""] * 5]]
    rows += [["Hopper-v5", m, k, 0.3 + 0.01 * k, 1.2 + 0.02 * k, 0.01 * k, 2.0 + 0.1 * k, 1.5]
             for k, m in enumerate(["ppo", "ppo", "ipd", "ipd"])]
    with open(report / "members.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["task", "method", "member", *NAMES])
        writer.writerows(rows)
    done = subprocess.run([sys.executable, str(SCRIPT), str(report)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "CartPole-v1 skipped" in done.stderr
    table = [line for line in done.stdout.splitlines() if "| Hopper-v5 |" in line]
    # Two members a population: too few for a verdict, as in the report; stride (all 1.5) is left out.
    assert len(table) == 2 and table[1].split(" | ")[2] == "ipd" and table[1].rstrip().endswith("|  |")
