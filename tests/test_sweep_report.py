"""The sweep report: each cell's comparisons gathered into one row, and the default a sweep
supports picked by its stated rule (hand-written cell reports, no training)."""

from __future__ import annotations

import csv
import io
import json

import pytest

from agents.reporting.sweep import SWEEP_FIELDS, is_sweep, read_cell, supported_cell, sweep_csv, write_sweep_report
from agents.runs.grid_layout import sweep_cells
from agents.runs.grid_results import GridResultsError

COLUMNS = "task,method,quantity,kind,n,estimate,low,high,vs_ppo,vs_ppo_low,vs_ppo_high,p,verdict"


def _write_cell(folder, *, ret, ret_verdict, state, state_low, state_high, success, early):
    """A cell report's two files, as write_report writes them (only the rows the sweep reads)."""
    folder.mkdir(parents=True)
    lines = [COLUMNS,
             "Hopper-v5,ppo,eval_return,difference,3,2500,1600,3000,,,,,",
             "Hopper-v5,ppo,final_training_return,difference,3,1800,1600,2050,,,,,",
             f"Hopper-v5,ipd,eval_return,difference,3,{ret},{ret - 500},{ret + 500},{ret - 2500},{ret - 3000},"
             f"{ret - 2000},0.5,{ret_verdict}",
             f"Hopper-v5,ipd,state_uniqueness_min,ratio,3,0.4,0.3,0.5,{state},{state_low},{state_high},0.2,"
             + ("above" if state_low > 1 else "indistinguishable"),
             f"Hopper-v5,ipd,success_project,rate,3,{success},0,1,,,,,"]
    (folder / "comparisons.csv").write_text("\n".join(lines) + "\n")
    (folder / "table1.csv").write_text("task,method,early_ratio\nHopper-v5,ppo,0.0\n"
                                       f"Hopper-v5,ipd,{early}\n")


def test_a_cell_report_becomes_one_row_with_its_intervals_and_verdicts(tmp_path):
    _write_cell(tmp_path / "c", ret=2600, ret_verdict="indistinguishable", state=1.3, state_low=0.9,
                state_high=1.8, success=1.0, early=0.05)
    (row,) = read_cell(tmp_path / "c", "r0=1,tS=100", 1.0, 100)
    assert (row.cell, row.r0, row.start_step, row.task, row.method, row.members) == (
        "r0=1,tS=100", 1.0, 100, "Hopper-v5", "ipd", 3)
    assert (row.get("eval_return"), row.get("eval_return_vs_ppo"), row.get("eval_return_verdict")) == (
        2600.0, 100.0, "indistinguishable")
    assert (row.get("state_div_vs_ppo"), row.get("state_div_vs_ppo_low"), row.get("state_div_vs_ppo_high")) == (
        1.3, 0.9, 1.8)
    assert row.get("final_return") is None  # the cell's report has no such row: left empty, not made up
    assert (row.get("success_project"), row.get("early_ratio")) == (1.0, 0.05)
    written = list(csv.DictReader(io.StringIO(sweep_csv([row]).decode())))
    assert list(written[0]) == SWEEP_FIELDS and written[0]["state_div_vs_ppo"] == "1.3"
    with pytest.raises(GridResultsError, match="comparisons.csv: missing"):
        read_cell(tmp_path / "nothing", "x", None, None)


def test_the_supported_default_is_the_most_diverse_cell_that_loses_neither_return_nor_members(tmp_path):
    cells = {  # name: (return, verdict, state ratio and interval, success)
        "r0=0.6": (2600, "indistinguishable", (1.1, 0.8, 1.4), 1.0),
        "r0=1": (2700, "indistinguishable", (1.6, 1.1, 2.2), 1.0),
        "r0=1.2": (900, "below", (2.5, 1.8, 3.0), 1.0),  # most diverse, but it lost return
        "r0=1.4": (2500, "indistinguishable", (2.0, 1.2, 2.9), 2 / 3),  # a member below the bar
    }
    rows = []
    for name, (ret, verdict, (state, low, high), success) in cells.items():
        _write_cell(tmp_path / name, ret=ret, ret_verdict=verdict, state=state, state_low=low, state_high=high,
                    success=success, early=0.1)
        rows += read_cell(tmp_path / name, name, float(name[3:]), None)
    best, why = supported_cell(rows, "Hopper-v5")
    assert best.cell == "r0=1"
    assert why.startswith("2 of 4 cells") and "1.60 [1.10, 2.20]" in why
    assert "overlaps that of r0=0.6, so the pick over those is a point estimate" in why  # 1.4 > 1.1
    _write_cell(tmp_path / "apart", ret=2600, ret_verdict="indistinguishable", state=0.95, state_low=0.8,
                state_high=1.05, success=1.0, early=0.1)
    apart = read_cell(tmp_path / "apart", "apart", 0.6, None)
    best, why = supported_cell([r for r in rows if r.cell == "r0=1"] + apart, "Hopper-v5")
    assert best.cell == "r0=1" and "point estimate" not in why and "plain PPO" not in why
    _write_cell(tmp_path / "idle", ret=2600, ret_verdict="indistinguishable", state=1.7, state_low=1.2,
                state_high=2.3, success=1.0, early=0.0)  # the constraint never acted
    best, why = supported_cell(read_cell(tmp_path / "idle", "idle", 0.6, None), "Hopper-v5")
    assert best.cell == "idle" and why.startswith("1 of 1 cells has") and "plain PPO in effect" in why
    assert why.endswith("no cell whose constraint acted passes the rule")
    both = read_cell(tmp_path / "idle", "idle", 0.6, None) + [r for r in rows if r.cell == "r0=1"]
    best, why = supported_cell(both, "Hopper-v5")
    assert best.cell == "idle" and why.endswith("of the cells whose constraint acted, r0=1 ranks first")
    none, why = supported_cell([r for r in rows if r.cell in ("r0=1.2", "r0=1.4")], "Hopper-v5")
    assert none is None and "has every member at the success bar" in why and "closest: r0=1.4, 2 of 3" in why
    none, why = supported_cell([r for r in rows if r.cell == "r0=1.2"], "Hopper-v5")
    assert none is None and "returns below PPO" in why
    # too few members for a verdict: no default, even with a return that looks fine
    _write_cell(tmp_path / "small", ret=2600, ret_verdict="", state=1.6, state_low=1.1, state_high=2.2,
                success=1.0, early=0.1)
    none, why = supported_cell(read_cell(tmp_path / "small", "small", 0.6, None), "Hopper-v5")
    assert none is None and "has a return verdict against PPO (too few members" in why
    unmeasured = read_cell(tmp_path / "r0=1", "r0=1", 1.0, None)
    unmeasured[0].values["state_div_vs_ppo"] = None
    none, why = supported_cell(unmeasured, "Hopper-v5")
    assert none is None and "state diversity" in why and "not measured" in why


def test_only_a_grid_with_several_cells_is_a_sweep(tmp_path):
    (tmp_path / "grid.json").write_text(json.dumps({"thresholds": [0.6, 1.0], "start_steps": [20]}))
    assert is_sweep(tmp_path)
    (tmp_path / "grid.json").write_text(json.dumps({"thresholds": [], "start_steps": [20]}))
    assert not is_sweep(tmp_path)
    with pytest.raises(GridResultsError, match="lists no sweep"):
        write_sweep_report(tmp_path, tmp_path / "out", write_cell=lambda c, o: None)
    assert not is_sweep(tmp_path / "absent")
    # cell names list only what is swept; a single tS rides along with every cell
    assert sweep_cells([0.6, 1.0], [20]) == [("r0=0.6", 0.6, 20), ("r0=1", 1.0, 20)]
    assert [name for name, _, _ in sweep_cells([0.6], [20, 100])] == ["tS=20", "tS=100"]


def test_the_sweep_figure_draws_many_cells_with_a_key(tmp_path):
    from agents.reporting.figures import sweep_cells_figure

    points = [(f"r0={r},tS={t}", "ipd", 1.0 + 0.1 * i, 0.9 + 0.1 * i, 1.2 + 0.1 * i,
               {"eval_return": (1000.0 + 100 * i, 800.0, 1500.0 + 100 * i), "final_return": (None, None, None)})
              for i, (r, t) in enumerate((r, t) for r in (0.6, 1.0, 1.2) for t in (20, 100, 200))]
    path = sweep_cells_figure(points, {"eval_return": (1800.0, 1100.0, 3000.0)}, tmp_path / "sweep.png",
                              task="Hopper-v5")
    assert path.stat().st_size > 10_000  # nine cells: numbered points and a key, no final-return points
