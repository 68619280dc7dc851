"""``scripts/report.py`` (:mod:`agents.reporting.report`, :mod:`~agents.reporting.table1`): the report of a
grid of population runs.

A tiny grid (Hopper-v5, PPO and IPD, 2 members of 2048 steps each) is trained once for the
module; the report's numbers are checked against figures recomputed here from the run files.
"""

from __future__ import annotations

import csv
import ctypes.util
import errno
import io
import json
import math
import os
import re
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
from helpers import small_population_config

from agents import train_population
from agents.reporting import figures
from agents.runs.grid_results import GridResultsError, load_grid
from agents.reporting.report import RenderSettings, pooled_uniqueness, write_report
from agents.evaluation.state_distance import StateSpace, mmd
from agents.reporting.verdicts import comparisons, verdict_paragraphs
from ipd_zoo import Population, uniqueness_matrix

ROOT = Path(__file__).resolve().parents[1]
TASK = "Hopper-v5"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def grid(tmp_path_factory) -> Path:
    """``grid/Hopper-v5/{ppo,ipd}``: two tiny populations (a few seconds each)."""
    root = tmp_path_factory.mktemp("report") / "grid"
    for method in ("ppo", "ipd"):
        config = small_population_config(root / TASK / method, method=method, checkpoint_every=10)
        train_population(config, log=lambda line: None)
    return root


@pytest.fixture(scope="module")
def report(grid, tmp_path_factory) -> Path:
    """The report of :func:`grid`, written by the real command line without rendering."""
    out = tmp_path_factory.mktemp("report_out")
    done = _report(str(grid), "--out", str(out), "--no-render")
    assert done.returncode == 0, done.stderr
    return out


def _report(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / "report.py"), *args],
                          capture_output=True, text=True, timeout=300, cwd=ROOT, env={**os.environ, **(env or {})})


def _one_line_error(done: subprocess.CompletedProcess, *fragments: str) -> None:
    assert done.returncode == 2, (done.stdout, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


# ---------------------------------------------------------------------------------------- recomputed by hand
def _metrics(run: Path) -> dict[int, list[dict[str, str]]]:
    with open(run / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    out: dict[int, list[dict[str, str]]] = {}
    for r in rows:
        out.setdefault(int(r["member"]), []).append(r)
    return out


def _trailing_means(values: list[float], window: int = 5) -> list[float]:
    """The 5-iteration trailing mean of the finite values, at every iteration (NaN before any)."""
    seen, out = [], []
    for v in values:
        if math.isfinite(v):
            seen.append(v)
        out.append(float(np.mean(seen[-window:])) if seen else math.nan)
    return out


def _returns(rows: list[dict[str, str]]) -> list[float]:
    return [float(r["episode_return_mean"]) if r["episode_return_mean"] else math.nan for r in rows]


def _evaluation_returns(run: Path) -> list[float]:
    return [float(np.load(path)["returns"].mean()) for path in sorted((run / "eval").glob("member_*.npz"))]


def _mean_pairwise(run: Path) -> float:
    """Mean off-diagonal D^rho of the population, each row on its own member's evaluation states."""
    members = Population(run / "population").members()
    states = [np.load(run / "eval" / f"{m.name}.npz")["states"] for m in members]
    matrix = uniqueness_matrix([m.policy for m in members], states)
    return float(matrix[~np.eye(len(members), dtype=bool)].mean())


def _csv_rows(report: Path) -> dict[tuple[str, str], dict[str, str]]:
    with open(report / "table1.csv", newline="") as fh:
        return {(r["task"], r["method"]): r for r in csv.DictReader(fh)}


# ---------------------------------------------------------------------------------------- tests
def _png_size(path: Path, limit: int = 150_000) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, path
    assert len(data) < limit, f"{path.name} is {len(data)} bytes"
    image = imageio.imread(io.BytesIO(data))
    assert image.ndim == 3 and image.shape[2] in (3, 4) and image.std() > 1, path  # a picture, not a blank
    return image.shape[1], image.shape[0]


@pytest.mark.slow  # ~15 s: trains the module's grid (two populations) and starts the command line
def test_report_writes_markdown_table_and_figures(report):
    text = (report / "report.md").read_text()
    assert "## Table 1" in text and "Motion strips were not rendered (`--no-render`)" in text
    linked = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", text)
    assert sorted(linked) == sorted(p.name for p in report.glob("*.png"))
    dpi, heatmap = figures.DPI, (3.5 + 0.3 * 4 + 1.5, 3.5 + 0.3 * 4)  # four members
    expected = {  # width x height in inches of each figure, as figures.py lays them out
        "fig5_return_boxes.png": (5.0, 4.0),
        f"learning_curves_{TASK}.png": (12.0, 4.0),  # two methods side by side
        f"uniqueness_{TASK}.png": heatmap,
        f"state_distance_{TASK}.png": heatmap,
        "behaviour_map.png": (15.0, 4.2),  # one task: a row of three descriptor panels
    }
    assert set(expected) | {"fig3_uniqueness_vs_return.png"} == set(linked)
    for name, (w, h) in expected.items():
        assert _png_size(report / name) == (round(w * dpi), round(h * dpi)), name
    # Fig. 3 is drawn for print: 7 x 5.5 inches at 150 dpi.
    assert _png_size(report / "fig3_uniqueness_vs_return.png", limit=400_000) == (1050, 825)
    # Each figure has a caption saying what to look at, and the paragraph judges IPD on intervals.
    assert text.count("\n*") >= len(linked)
    assert "not met" not in text and "Overall" not in text
    assert re.search(rf"\*\*{TASK}\*\*: IPD against PPO — return, final training \(paper\): "
                     r"not judged \(fewer than 3 members a population\) \(difference -?\d+ \[-?\d+, -?\d+\], "
                     r"p = [01]\.\d\d\)", text)  # two members a population: an interval, no verdict


@pytest.mark.slow  # shares the module's grid
def test_table_numbers_equal_the_run_files(grid, report):
    rows = _csv_rows(report)
    ppo_run, ipd_run = grid / TASK / "ppo", grid / TASK / "ipd"
    ipd = rows[(TASK, "ipd")]

    returns = _evaluation_returns(ipd_run)
    assert float(ipd["return_mean"]) == pytest.approx(np.mean(returns), rel=1e-9)
    assert float(ipd["return_std"]) == pytest.approx(np.std(returns), rel=1e-9)
    table = (report / "report.md").read_text()
    assert f"| {TASK} | IPD | 2 | {np.mean(returns):.1f} ± {np.std(returns):.1f} |" in table

    bar = np.mean([_trailing_means(_returns(r))[-1] for r in _metrics(ppo_run).values()])
    reached = [any(v >= bar for v in _trailing_means(_returns(r)) if math.isfinite(v))
               for r in _metrics(ipd_run).values()]
    assert float(ipd["success_bar"]) == pytest.approx(bar, rel=1e-9)
    assert float(ipd["success_rate"]) == pytest.approx(np.mean(reached))

    relative = _mean_pairwise(ipd_run) / _mean_pairwise(ppo_run)
    assert float(ipd["relative_uniqueness"]) == pytest.approx(relative, rel=1e-9)
    assert float(rows[(TASK, "ppo")]["relative_uniqueness"]) == pytest.approx(1.0)

    early = 0.0
    for member_rows in _metrics(ipd_run).values():
        n = np.array([float(r["episodes"] or 0) for r in member_rows])
        e = np.array([float(r["early_ratio"] or "nan") for r in member_rows])
        done = n > 0
        early += (n[done] * e[done]).sum() / n[done].sum() / 2  # mean over the two members
    assert float(ipd["early_ratio"]) == pytest.approx(early, rel=1e-9, abs=1e-12)
    assert int(ipd["steps_per_member"]) == 2048 and float(ipd["threshold"]) == 0.6 and ipd["select"] == "eval (3 episodes every 5 iterations from 50% of training)"


def _members_csv(report: Path) -> list[dict[str, str]]:
    with open(report / "members.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.slow  # shares the module's grid
def test_members_csv_and_distance_matrices_agree_with_the_summaries(grid, report):
    members = _members_csv(report)
    summaries = {m: json.loads((grid / TASK / m / "summary.json").read_text()) for m in ("ppo", "ipd")}
    assert [(r["method"], int(r["member"])) for r in members] == [(m, i) for m in ("ppo", "ipd") for i in (0, 1)]
    with np.load(report / f"distances_{TASK}.npz") as npz:
        labels, action, state = list(npz["labels"]), npz["action"], npz["state"]
        gait, gait_names = npz["gait"], list(npz["gait_names"])
        floor, source = float(npz["noise_floor"]), str(npz["space_source"])
    assert labels == [f"{r['method']} m{r['member']}" for r in members]  # the order of members.csv
    twins = np.zeros((4, 4), dtype=bool)
    twins[0, 2] = twins[2, 0] = True  # IPD's first member has no peers: the same policy as PPO's first (seed 0)
    for matrix in (action, state):
        assert matrix.shape == (4, 4) and np.allclose(matrix, matrix.T) and np.all(np.diag(matrix) == 0)
        assert np.all(matrix[twins] == 0) and np.all(matrix[~np.eye(4, dtype=bool) & ~twins] > 0)
    assert source == "ppo" and 0 < floor < np.sqrt(2)
    for row in members:
        mine = summaries[row["method"]]["members"][int(row["member"])]
        assert row["name"] == mine["name"] and int(row["seed"]) == mine["seed"]
        assert float(row["eval_return"]) == mine["eval_return_mean"]
        assert float(row["action_uniqueness_min"]) == mine["uniqueness_min"]
        assert float(row["action_uniqueness_mean"]) == mine["uniqueness_mean"]
        assert set(mine["descriptors"]) == {"contact_foot_geom", "torso_height", "torso_pitch", "forward_velocity",
                                            "stride_frequency"}
        for key, value in mine["descriptors"].items():  # the descriptors training wrote, not a new measure
            assert (row[key] == "" and value is None) or float(row[key]) == value
        # State uniqueness of a 2-member population: the MMD to the other member, in PPO's space.
        rows = [i for i, r in enumerate(members) if r["method"] == row["method"]]
        here = members.index(row)
        other = next(i for i in rows if i != here)
        assert float(row["state_uniqueness_min"]) == float(row["state_uniqueness_mean"]) == state[here, other]
        # Gait uniqueness: the descriptor distance to the other member, each descriptor over all members' spread.
        usable = [n for n in mine["descriptors"]
                  if all(r[n] != "" for r in members) and np.std([float(r[n]) for r in members]) > 1e-9]
        assert gait_names and gait_names == usable  # every descriptor all members have and that varies
        x = np.array([[float(r[n]) for n in gait_names] for r in members])
        z = x / x.std(axis=0)
        assert np.allclose(gait, np.sqrt(((z[:, None] - z[None]) ** 2).sum(-1)), rtol=1e-12, atol=0)
        assert float(row["gait_uniqueness_min"]) == float(row["gait_uniqueness_mean"]) == gait[here, other]
        metrics = _metrics(grid / TASK / row["method"])[int(row["member"])]
        n = np.array([float(r["episodes"] or 0) for r in metrics])
        done = np.flatnonzero(n > 0)
        kept, total = [], 0.0
        for i in done[::-1]:  # trailing iterations until 100 finished episodes
            kept.append(i)
            total += n[i]
            if total >= 100:
                break
        expected = sum(n[i] * float(metrics[i]["episode_return_mean"]) for i in kept) / total
        assert float(row["final_training_return"]) == pytest.approx(expected, rel=1e-12)
        assert row["success_project"] in ("0", "1") and row["success_official"] in ("0", "1")
    # PPO's state space is its own population's in summary.json too: the same state uniqueness.
    ppo_states = [np.load(grid / TASK / "ppo" / "eval" / f"member_00{i}.npz")["states"] for i in (0, 1)]
    by_hand = mmd(ppo_states[0], ppo_states[1], StateSpace.fit(ppo_states))
    for row in members[:2]:
        recorded = summaries["ppo"]["members"][int(row["member"])]["state_uniqueness_min"]
        assert float(row["state_uniqueness_min"]) == pytest.approx(recorded, rel=1e-9) == pytest.approx(by_hand)
    assert summaries["ppo"]["state_distance_matrix"][0][1] == pytest.approx(by_hand, rel=1e-12)
    # The noise floor and the behaviour map are in the report.
    text = (report / "report.md").read_text()
    assert f"State noise floor (the same policy under other evaluation seeds, 2 members): {floor:.3f}" in text
    assert "](behaviour_map.png)" in text and "[members.csv](members.csv)" in text
    contact = np.mean([float(r["contact_foot_geom"]) for r in members if r["method"] == "ppo"])
    gaits = text.split("## Gaits")[1].split("## What this shows")[0]
    assert f"| {TASK} | PPO | 2 | {contact:.3g} [" in gaits
    with open(report / "comparisons.csv", newline="") as fh:
        compared = {(r["method"], r["quantity"]): r for r in csv.DictReader(fh)}
    ret = compared[("ipd", "eval_return")]
    mean = np.mean([float(r["eval_return"]) for r in members if r["method"] == "ipd"])
    assert float(ret["estimate"]) == pytest.approx(mean) and float(ret["low"]) <= mean <= float(ret["high"])
    assert ret["verdict"] == "" and 0 < float(ret["p"]) <= 1  # two members a population: no verdict


@pytest.mark.slow  # shares the module's grid
def test_a_logged_would_be_early_ratio_is_the_one_reported(grid, tmp_path):
    copy = tmp_path / "grid"
    for method in ("ppo", "ipd"):
        shutil.copytree(grid / TASK / method, copy / TASK / method,
                        ignore=shutil.ignore_patterns("checkpoints", "tensorboard"))
    metrics = copy / TASK / "ipd" / "metrics.csv"  # as WSR/TNB log it: the ratio the constraint would have had
    with open(metrics, newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(metrics, "w", newline="") as fh:
        writer = csv.DictWriter(fh, [*rows[0], "would_be_early_ratio"])
        writer.writeheader()
        writer.writerows({**r, "would_be_early_ratio": "0.5"} for r in rows)
    write_report(copy, tmp_path / "out", render=None, gait_episodes=0, log=lambda line: None)
    assert float(_csv_rows(tmp_path / "out")[(TASK, "ipd")]["early_ratio"]) == 0.5  # not the logged early_ratio
    ipd = [r for r in _members_csv(tmp_path / "out") if r["method"] == "ipd"]
    assert [float(r["early_ratio_would_be"]) for r in ipd] == [0.5, 0.5]
    assert [r["success_official"] for r in ipd] == ["0", "0"]  # 0.5 is not below 0.1, whatever the return


REPRO = ROOT / "benchmarks" / "data" / "repro" / "hopper-1m"


@pytest.mark.slow  # ~10 s: the committed 5 x 1M Hopper grid, without its stores
@pytest.mark.skipif(not REPRO.is_dir(), reason="the committed repro grid is not in this checkout")
def test_the_committed_grid_without_stores_gets_interval_verdicts(tmp_path):
    shutil.copytree(REPRO, tmp_path / "grid")
    done = _report(str(tmp_path / "grid"), "--out", str(tmp_path / "report"), "--no-render")
    assert done.returncode == 0, done.stderr
    text = (tmp_path / "report" / "report.md").read_text()
    assert "no population store for ppo, ipd, wsr, tnb (population/ was not kept)" in text
    # One failed PPO seed no longer makes IPD's return "met": both forms are indistinguishable from PPO's.
    assert ("IPD against PPO — return, final training (paper): **indistinguishable**" in text
            and "return, evaluation of the kept checkpoint: **indistinguishable**" in text)
    members = _members_csv(tmp_path / "report")
    assert len(members) == 20 and {r["state_uniqueness_min"] for r in members} == {""}
    assert _members_csv(tmp_path / "report")[0]["final_training_return"] != ""  # metrics.csv is committed
    with np.load(tmp_path / "report" / "distances_Hopper-v5.npz") as npz:
        assert npz["state"].shape == (20, 20) and np.all(np.isnan(npz["state"]))


def test_empty_run_directory_is_one_line(tmp_path):
    (tmp_path / "runs").mkdir()
    out = tmp_path / "report"
    _one_line_error(_report(str(tmp_path / "runs"), "--out", str(out)), "holds no finished populations")
    assert not out.exists()


@pytest.mark.slow  # shares the module's grid
def test_bad_grids_are_one_line_errors(grid, tmp_path):
    # A plain-PPO baseline of another task, filed under Walker2d-v5.
    wrong = tmp_path / "wrong"
    (wrong / "Walker2d-v5").mkdir(parents=True)
    os.symlink(grid / TASK / "ppo", wrong / "Walker2d-v5" / "ppo")
    _one_line_error(_report(str(wrong), "--no-render"), "baseline", "trained on Hopper-v5, not Walker2d-v5")
    assert not (wrong / "report").exists()
    # A method directory whose name is no method.
    unknown = tmp_path / "unknown"
    (unknown / TASK).mkdir(parents=True)
    os.symlink(grid / TASK / "ipd", unknown / TASK / "ipd_v2")
    _one_line_error(_report(str(unknown), "--no-render"), "unknown method directory 'ipd_v2'", "ppo, ipd, wsr, tnb")
    # One population's run directory instead of the grid (in-process: the same main()).
    with pytest.raises(GridResultsError, match="one population's run directory; pass the grid directory"):
        load_grid(grid / TASK / "ipd")


@pytest.mark.slow  # shares the module's grid
def test_task_without_baseline_gets_dashes_notes_and_its_heatmap(grid, tmp_path):
    alone = tmp_path / "alone"
    (alone / TASK).mkdir(parents=True)
    shutil.copytree(grid / TASK / "ipd", alone / TASK / "ipd", ignore=shutil.ignore_patterns("checkpoints", "tensorboard"))
    (alone / TASK / "ipd" / "eval" / "member_001.npz").unlink()  # a member whose evaluation states were lost
    spec = {"tasks": [TASK], "methods": ["ipd"], "members": 3, "budgets": {TASK: 2500}, "preset": "default", "seed": 0}
    (alone / "grid.json").write_text(json.dumps(spec))
    write_report(alone, tmp_path / "out", render=None, log=lambda line: None)
    text = (tmp_path / "out" / "report.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith(f"| {TASK} | IPD"))
    cells = [cell.strip() for cell in row.strip("|").split("|")]
    assert cells[4:6] == ["—", "—"] and cells[3] != "—"  # success rate and relative uniqueness; the return stays
    assert f"no ppo population for {TASK}" in text and "no PPO population, so no method is compared with PPO" in text
    assert f"{TASK}: no ppo population, so the state space is standardised by all members" in text
    assert _csv_rows(tmp_path / "out")[(TASK, "ipd")]["success_rate"] == ""
    # grid.json: the planned budget (2048 steps ran: whole iterations), the members still missing, the preset.
    assert "2,048 environment steps per member (grid.json budget 2,500" in text
    assert f"{TASK}/ipd has 2 of the grid's 3 members" in text and "preset default; seed 0" in text
    # The heatmap evaluates the member again rather than failing.
    assert _png_size(tmp_path / "out" / f"uniqueness_{TASK}.png")[0] > 100


@pytest.mark.slow  # shares the module's grid
@pytest.mark.parametrize("rule, shown", [
    ({"select": "last"}, "last"),
    ({"select": "best", "select_min_steps": 2048, "select_min_episodes": 10}, "best (window ≥ 2,048 steps, ≥ 10 episodes)"),
])
def test_methods_with_different_checkpoint_rules_get_a_selection_column(grid, tmp_path, rule, shown):
    mixed = tmp_path / "mixed"
    for method in ("ppo", "ipd"):
        shutil.copytree(grid / TASK / method, mixed / TASK / method,
                        ignore=shutil.ignore_patterns("checkpoints", "tensorboard"))
    settings = mixed / TASK / "ipd" / "run_config.json"
    settings.write_text(json.dumps({**json.loads(settings.read_text()), **rule}))
    write_report(mixed, tmp_path / "out", render=None, log=lambda line: None)
    text = (tmp_path / "out" / "report.md").read_text().split("## Both forms")[0]  # Table 1 alone
    assert "**the methods differ**, see the *Selection* column" in text
    header = next(line for line in text.splitlines() if line.startswith("| Task |"))
    column = [cell.strip() for cell in header.strip("|").split("|")].index("Selection")
    cells = {line.split("|")[2].strip(): line.strip("|").split("|")[column].strip()
             for line in text.splitlines() if line.startswith(f"| {TASK} |")}
    assert cells["IPD"] == shown and cells["PPO"] == "eval (3 episodes every 5 iterations from 50% of training)"


def _gl_missing() -> str | None:
    from agents.reporting import rendering

    try:
        rendering.check_gl()
    except rendering.RenderError as exc:
        return str(exc)
    return None


@pytest.mark.slow  # renders 4 short episodes off-screen
@pytest.mark.skipif(_gl_missing() is not None, reason=f"agents.reporting.rendering cannot render here: {_gl_missing()}")
def test_motion_strips_and_videos_render_off_screen(grid, tmp_path):
    settings = RenderSettings(snapshots=3, width=120, height=90, max_steps=12, videos=True, video_format="gif")
    write_report(grid, tmp_path, render=settings, log=lambda line: None)
    text = (tmp_path / "report.md").read_text()
    for method in ("ppo", "ipd"):
        strip = tmp_path / f"motion_{TASK}_{method}.png"
        assert f"]({strip.name})" in text
        width, height = _png_size(strip)
        assert height > 2 * 90 // 2 and width > 3 * 120 // 2  # two rows of three snapshots
        gif = tmp_path / "videos" / TASK / method / "member_001.gif"
        frames = imageio.mimread(gif)
        assert 2 <= len(frames) <= 13 and frames[0].shape[:2] == (90, 120)
    assert "Motion strips were not rendered" not in text


@pytest.mark.slow  # shares the module's grid
@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is not None, reason="libOSMesa is installed here")
def test_missing_gl_library_is_one_line_naming_it(grid, tmp_path):
    out = tmp_path / "report"
    done = _report(str(grid), "--out", str(out), env={"MUJOCO_GL": "osmesa"})
    _one_line_error(done, "libOSMesa", "not installed")
    assert not out.exists()  # checked before anything is written


def test_verdicts_are_read_off_the_intervals_not_the_point_estimates():
    def member(method: str, ret: float, u: float) -> dict:
        return {"task": TASK, "method": method, "eval_return": ret, "final_training_return": ret,
                "action_uniqueness_mean": u, "success_project": True}

    # PPO's median is above IPD's but one PPO seed failed: the means differ, the intervals overlap.
    ppo = [member("ppo", r, u) for r, u in ((3562, 1.0), (3600, 1.1), (3550, 0.9), (3580, 1.0), (1200, 1.0))]
    ipd = [member("ipd", r, u) for r, u in ((3536, 2.0), (3500, 2.1), (3540, 1.9), (3520, 2.0), (3510, 2.2))]
    found = comparisons(ppo + ipd)
    by = {c.quantity.key: c for c in found if c.method == "ipd"}
    ret, uniq = by["eval_return"], by["action_uniqueness_mean"]
    assert ret.against.low < 0 < ret.against.high and ret.verdict == "indistinguishable"
    assert uniq.against.low > 1 and uniq.verdict == "above" and uniq.p == pytest.approx(2 / 252)  # exact, 5 vs 5
    assert by["success_project"].verdict is None  # a rate gets its interval, not a verdict
    (text,) = verdict_paragraphs(found)
    assert "return, evaluation of the kept checkpoint: **indistinguishable** (difference" in text
    assert f"relative uniqueness, action, mean: **above** (ratio {uniq.against.estimate:.2f} [" in text
    assert "met" not in text
    # Every IPD member below every PPO member: below, whatever the point estimates say.
    worse = [member("ipd", r, 0.5) for r in (100, 110, 120, 130, 140)]
    low = {c.quantity.key: c for c in comparisons(ppo + worse) if c.method == "ipd"}
    assert low["eval_return"].verdict == "below" and low["action_uniqueness_mean"].verdict == "below"
    (alone,) = verdict_paragraphs(comparisons(ipd))
    assert "no PPO population" in alone
    # Two members a side: the interval is printed, no verdict is drawn from it.
    pair = {c.quantity.key: c for c in comparisons(ppo[:2] + ipd[:2]) if c.method == "ipd"}
    assert pair["action_uniqueness_mean"].against is not None and pair["action_uniqueness_mean"].verdict is None
    assert "not judged (fewer than 3 members a population)" in verdict_paragraphs(comparisons(ppo[:2] + ipd[:2]))[0]


def test_pooled_uniqueness_is_the_mean_over_the_pooled_states(make_mlp):
    policies = [make_mlp(seed, 11, 3) for seed in range(3)]
    rng = np.random.default_rng(0)
    states = [rng.normal(size=(n, 11)) for n in (40, 70, 25)]
    pooled = np.concatenate(states)
    chunked = pooled_uniqueness(policies, states, max_states=10_000, chunk=16)
    np.testing.assert_allclose(chunked, uniqueness_matrix(policies, pooled), rtol=1e-12)
    assert np.allclose(chunked, chunked.T) and chunked[0, 1] > 0
    # Capped: an equal share of each member's states (every 2nd of 40 -> 20, and so on).
    capped = pooled_uniqueness(policies, states, max_states=60)
    share = [s[np.linspace(0, len(s) - 1, min(20, len(s))).astype(int)] for s in states]
    np.testing.assert_allclose(capped, uniqueness_matrix(policies, np.concatenate(share)), rtol=1e-12)


def test_load_grid_skips_unfinished_populations(tmp_path):
    run = tmp_path / "grid" / TASK / "ipd"
    run.mkdir(parents=True)
    (run / "run_config.json").write_text("{}")
    with pytest.raises(GridResultsError, match="no finished populations"):
        load_grid(tmp_path / "grid")


# ---------------------------------------------------------------------------------------- outputs
from cli_helpers import assert_one_line_error, leftovers  # noqa: E402


@pytest.mark.slow  # shares the module's grid
def test_out_that_is_a_file_fails_before_the_report(grid, tmp_path):
    target = tmp_path / "report.md"
    target.write_text("keep me")
    done = _report(str(grid), "--out", str(target))
    assert_one_line_error(done, f"--out {target} is a file, not a folder")
    assert target.read_text() == "keep me" and list(tmp_path.iterdir()) == [target]


def test_out_where_nothing_can_be_written(tmp_path):
    (tmp_path / "runs").mkdir()
    done = _report(str(tmp_path / "runs"), "--out", "/sys/ipd-report-out", "--no-render")
    assert_one_line_error(done, "--out /sys/ipd-report-out", "cannot write in /sys")


@pytest.mark.slow  # shares the module's grid
def test_a_full_disk_is_one_line(grid, tmp_path, monkeypatch, capsys):
    from agents.apps.report import main

    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device", str(dst))

    monkeypatch.setattr(os, "replace", full)  # every atomic write ends in os.replace
    with pytest.raises(SystemExit) as exit_info:
        main([str(grid), "--out", str(tmp_path / "report"), "--no-render"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 2 and len(err) == 1, err
    assert "table1.csv: no space left on the device" in err[0]
    assert not leftovers(tmp_path) and not (tmp_path / "report" / "table1.csv").exists()


def _as_lagrangian(grid: Path, root: Path) -> Path:
    """The grid's PPO and IPD runs, and its IPD run once more as a Lagrangian-IPD population whose
    metrics.csv logs a multiplier (member i's last value: 0.25 + i)."""
    for method in ("ppo", "ipd"):
        shutil.copytree(grid / TASK / method, root / TASK / method, ignore=shutil.ignore_patterns("checkpoints", "tensorboard"))
    run = root / TASK / "lagrangian"
    shutil.copytree(grid / TASK / "ipd", run, ignore=shutil.ignore_patterns("checkpoints", "tensorboard"))
    for name in ("summary.json", "run_config.json"):
        data = json.loads((run / name).read_text())
        data["method"] = "lagrangian"
        if name == "summary.json":
            data["config"]["method"] = "lagrangian"
        (run / name).write_text(json.dumps(data))
    with open(run / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    with open(run / "metrics.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, [*rows[0], "lagrange_multiplier"])
        writer.writeheader()
        # earlier iterations of each member log 9.0: the report takes the last iteration's value
        last = {r["member"]: i for i, r in enumerate(rows)}
        writer.writerows({**r, "lagrange_multiplier": repr(0.25 + int(r["member"])) if last[r["member"]] == i else "9.0"}
                         for i, r in enumerate(rows))
    return root


@pytest.mark.slow  # shares the module's grid
def test_the_multiplier_and_the_roles_are_in_the_report(grid, tmp_path):
    copy = _as_lagrangian(grid, tmp_path / "grid")
    settings = copy / TASK / "lagrangian" / "run_config.json"
    settings.write_text(json.dumps({**json.loads(settings.read_text()), "novelty_signal": "step"}))
    write_report(copy, tmp_path / "out", render=None, gait_episodes=0, log=lambda line: None)
    members = _members_csv(tmp_path / "out")
    assert [r["lagrange_multiplier"] for r in members if r["method"] == "lagrangian"] == ["0.25", "1.25"]
    assert {r["lagrange_multiplier"] for r in members if r["method"] != "lagrangian"} == {""}
    text = (tmp_path / "out" / "report.md").read_text()
    assert "LAGRANGIAN: `lagrange_multiplier` at the end of training: m0 0.25, m1 1.25 (mean 0.75)" in text
    assert "`return_floor`" not in text  # the return guard's column, never logged here: no empty line
    # Named by role, not by a list of names: IPD enforces the constraint, the multiplier method only measures it.
    assert "threshold r0 = 0.6 (IPD's constraint; measured only by LAGRANGIAN)" in text
    # which U the multiplier priced (IPD's episode ends use none)
    assert "; U is each step's nearest-peer distance for LAGRANGIAN (--novelty-signal step)" in text


def test_figures_colour_methods_by_role(monkeypatch):
    from agents.methods import METHODS, get_method
    from agents.methods.roles import ROLE_COLOURS, measures_only, novelty_term

    assert figures.method_color("lagrangian") == ROLE_COLOURS["multiplier"]
    assert figures.method_color("ppo") == ROLE_COLOURS["baseline"]
    # A new method is coloured and worded by its role, with no change to the report.
    monkeypatch.setitem(METHODS, "wsr2", replace(get_method("wsr"), name="wsr2"))
    assert figures.method_color("wsr2") == ROLE_COLOURS["shaping"] and novelty_term("wsr2") and measures_only("wsr2")
    monkeypatch.setitem(METHODS, "mine", replace(get_method("wsr"), name="mine", colour="#123456"))
    assert figures.method_color("mine") == "#123456"
    assert figures.method_color("unknown") == "black"


@pytest.mark.slow  # shares the module's grid
def test_the_kept_mean_action_is_replayed_under_its_own_constraint(grid, report):
    """members.csv's own-constraint columns are those of the member's mean action replayed with the
    peers it trained against, under its recorded constraint, on its evaluation seeds; members without
    peers have none, and report.md tabulates them."""
    from agents.evaluation.rollouts import evaluate_under_constraint, evaluation_seed
    from agents.reporting.own_constraint import CONSTRAINT_EPISODES
    from ipd_zoo import ConstraintSpec

    rows = {(r["method"], int(r["member"])): r for r in _members_csv(report)}
    assert rows["ppo", 0]["own_constraint_cut_ratio"] == rows["ppo", 1]["own_constraint_cut_ratio"] == ""
    assert rows["ipd", 0]["own_constraint_cut_ratio"] == ""  # the first member has no peer
    store = Population(grid / TASK / "ipd" / "population")
    first, second = sorted(store.members(), key=lambda m: m.index)
    spec = ConstraintSpec(threshold=second.metadata["threshold"], **{
        k: v for k, v in second.metadata["constraint_spec"].items() if k not in ("threshold", "enforce")})
    returns, cut = evaluate_under_constraint(second.policy, TASK, [first.policy], spec, CONSTRAINT_EPISODES,
                                             seed=evaluation_seed(second.metadata["seed"]))
    assert float(rows["ipd", 1]["own_constraint_cut_ratio"]) == pytest.approx(cut.mean())
    assert float(rows["ipd", 1]["own_constraint_return"]) == pytest.approx(returns.mean())
    text = (report / "report.md").read_text()
    assert "## The kept policies under their own constraint" in text
    assert re.search(r"\| Hopper-v5 \| IPD \| 1 \| [0-9.]+ \| [0-9-]+ \| [0-9-]+ \| [01] of 1 \|", text)


def test_the_own_constraint_table_counts_members_never_ended_and_gives_intervals():
    from agents.reporting.own_constraint import own_constraint_table

    records = [{"task": "T", "method": "ipd", "own_constraint_cut_ratio": c, "own_constraint_return": r,
                "eval_return": 3000.0} for c, r in ((0.0, 3000.0), (1.0, 900.0), (0.0, 3100.0), (0.6, 1500.0))]
    records.append({"task": "T", "method": "ppo", "own_constraint_cut_ratio": None, "eval_return": 3000.0})
    table = own_constraint_table(records)
    assert len(table) == 3 and "| T | IPD | 4 | 0.40 [" in table[2] and table[2].endswith("| 2 of 4 |")
    assert own_constraint_table(records[-1:]) == []
