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


def test_nearest_gait_distances_and_the_ratio_to_ppo(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(6, 5))
    methods = ["ppo"] * 3 + ["ipd"] * 3
    _write(tmp_path / "r", [(m, tuple(v)) for m, v in zip(methods, x)])
    sys.path.insert(0, str(SCRIPT.parent))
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
