"""Lagrangian IPD's return guard (``--lagrange-return-floor``, ``--lagrange-reference``): the reference
curve read from a PPO run's metrics.csv, the multiplier's rule below and above the floor, its state,
and a whole run that logs the floor."""

from __future__ import annotations

import csv
import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agents.methods import StepSignals
from agents.methods.lagrangian import LagrangianHooks, LagrangianSettings
from agents.methods.return_guard import ReturnCurve, RollingReturn
from cli_helpers import assert_one_line_error

ROOT = Path(__file__).resolve().parents[1]


def _write_metrics(path: Path, rows: list[tuple[int, int, float]]) -> Path:
    """A metrics.csv with (member, global_step, episode_return_mean) rows (NaN written as empty)."""
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["member", "iteration", "global_step", "episode_return_mean", "episodes"])
        for i, (member, step, ret) in enumerate(rows):
            writer.writerow([member, i, step, "" if math.isnan(ret) else ret, 1])
    return path


def test_the_reference_is_the_members_mean_rolling_return_interpolated_by_step(tmp_path):
    # member 0: returns 10, 20, (none), 30, 40, 50, 60 at steps 100..700; rolling over the last 5 finite
    rows = [(0, 100 * (i + 1), r) for i, r in enumerate([10, 20, math.nan, 30, 40, 50, 60])]
    rows += [(1, 200, 100.0), (1, 400, 300.0)]  # member 1: two iterations, at other steps
    curve = ReturnCurve.from_metrics(_write_metrics(tmp_path / "metrics.csv", rows))
    np.testing.assert_allclose(curve.steps[0], [100, 200, 300, 400, 500, 600, 700])
    np.testing.assert_allclose(curve.returns[0], [10, 15, 15, 20, 25, 30, 40])  # (20+30+40+50+60)/5 = 40
    np.testing.assert_allclose(curve.returns[1], [100, 200])
    assert curve.at(300) == pytest.approx((15 + 150) / 2)  # member 1 halfway between its two iterations
    assert curve.at(0) == pytest.approx((10 + 100) / 2)  # before the first: the first value
    assert curve.at(10_000) == pytest.approx((40 + 200) / 2)  # after the last: the last value
    assert ReturnCurve.from_metrics(tmp_path).at(300) == curve.at(300)  # the run directory names its metrics.csv


def test_a_reference_run_of_another_task_is_refused_and_a_bare_file_is_taken_as_given(tmp_path):
    run = tmp_path / "walker-ppo"
    run.mkdir()
    _write_metrics(run / "metrics.csv", [(0, 100, 5.0)])
    (run / "run_config.json").write_text(json.dumps({"env": "Walker2d-v5", "method": "ppo"}))
    settings = LagrangianSettings(lagrange_return_floor=0.9, lagrange_reference=str(run))
    assert ReturnCurve.from_metrics(run).task == "Walker2d-v5"
    with pytest.raises(ValueError, match=r"--lagrange-reference .*walker-ppo trained on Walker2d-v5, not Hopper-v5"):
        settings.check_inputs(env="Hopper-v5")
    settings.check_inputs(env="Walker2d-v5")
    bare = _write_metrics(tmp_path / "copied.csv", [(0, 100, 5.0)])  # no run_config.json beside it: no task to check
    assert ReturnCurve.from_metrics(bare).task is None
    LagrangianSettings(lagrange_return_floor=0.9, lagrange_reference=str(bare)).check_inputs(env="Hopper-v5")


def test_a_reference_that_cannot_serve_is_refused_naming_the_file(tmp_path):
    with pytest.raises(ValueError, match=r"return reference .*missing\.csv: cannot read it"):
        ReturnCurve.from_metrics(tmp_path / "missing.csv")
    other = tmp_path / "other.csv"
    other.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match=r"no column member, global_step, episode_return_mean \(is it a metrics.csv\?\)"):
        ReturnCurve.from_metrics(other)
    with pytest.raises(ValueError, match="no member finished a training episode"):
        ReturnCurve.from_metrics(_write_metrics(tmp_path / "m.csv", [(0, 100, math.nan)]))
    cut = _write_metrics(tmp_path / "cut.csv", [(0, 100, 5.0), (0, 200, 7.0)])
    cut.write_text(cut.read_text() + "0,3,30")  # a line cut by a crash: skipped, not read as step 30
    kept = ReturnCurve.from_metrics(cut)
    np.testing.assert_allclose(kept.steps[0], [100, 200])
    np.testing.assert_allclose(kept.returns[0], [5, 6])
    bad = _write_metrics(tmp_path / "bad.csv", [(0, 100, 5.0)])
    bad.write_text(bad.read_text().replace(",5.0,", ",five,"))
    with pytest.raises(ValueError, match="member 0 has a row that is not a number"):
        ReturnCurve.from_metrics(bad)


def test_a_floor_needs_a_reference_and_a_valid_fraction():
    with pytest.raises(ValueError, match="--lagrange-return-floor needs --lagrange-reference"):
        LagrangianSettings(lagrange_return_floor=0.9)
    for bad in (-0.1, float("nan"), True, "0.9"):
        with pytest.raises(ValueError, match="--lagrange-return-floor must be a finite number >= 0"):
            LagrangianSettings(lagrange_return_floor=bad, lagrange_reference="x")
    with pytest.raises(ValueError, match=r"return reference .*nowhere: cannot read it"):
        LagrangianHooks(0.5, LagrangianSettings(lagrange_return_floor=0.9, lagrange_reference="/nowhere"))
    with pytest.raises(ValueError, match="--lagrange-reference is the return guard's: give --lagrange-return-floor"):
        LagrangianSettings(lagrange_reference="runs/ppo")  # a reference that would do nothing


def _guarded(reference_return: float, floor: float = 0.5, init: float = 2.0, start: int = 0) -> LagrangianHooks:
    curve = ReturnCurve(steps=(np.array([0.0, 1000.0]),), returns=(np.array([reference_return, reference_return]),))
    settings = LagrangianSettings(lagrange_init=init, lagrange_lr=0.1, lagrange_return_floor=floor, lagrange_reference="ref",
                                  lagrange_guard_start=start)
    return LagrangianHooks(threshold=1.0, settings=settings, reference=curve)


def _iteration(hooks: LagrangianHooks, episode_return: float, u: float = 0.2, step: int = 500) -> dict[str, float]:
    hooks.streams(StepSignals.of(np.ones(2), np.full(2, u)))  # violation r0 - U = 0.8
    hooks.record_iteration({"episode_return_mean": episode_return}, step)
    return hooks.end_iteration()


def test_below_the_floor_lambda_shrinks_by_the_shortfall_and_above_it_follows_r0():
    hooks = _guarded(reference_return=400.0, floor=0.5)  # floor 200
    out = _iteration(hooks, 150.0)  # rolling 150: shortfall (200 - 150) / 200 = 0.25
    assert out == {"lagrange_multiplier": pytest.approx(2.0 * 0.75), "return_floor": pytest.approx(200.0)}
    out = _iteration(hooks, 450.0)  # rolling (150 + 450) / 2 = 300 >= 200: the ordinary rule, + 0.1 * 0.8
    assert out["lagrange_multiplier"] == pytest.approx(1.5 + 0.08)
    out = _iteration(hooks, math.nan)  # no episode finished: the rolling return stays 300
    assert out["lagrange_multiplier"] == pytest.approx(1.58 + 0.08)
    far_behind = _guarded(reference_return=400.0, floor=0.5)
    assert _iteration(far_behind, -50.0)["lagrange_multiplier"] == 0.0  # a shortfall past the whole floor: 0, not below


def test_the_guard_leaves_the_rule_alone_before_any_episode_or_where_the_floor_is_not_positive():
    before = _guarded(reference_return=400.0)
    assert _iteration(before, math.nan)["lagrange_multiplier"] == pytest.approx(2.0 + 0.08)
    negative = _guarded(reference_return=-30.0)  # early PPO can return less than 0: no floor to keep
    out = _iteration(negative, -100.0)
    assert out["lagrange_multiplier"] == pytest.approx(2.08) and out["return_floor"] == pytest.approx(-15.0)


def test_before_its_start_step_the_guard_does_not_bind_and_from_it_on_it_does():
    hooks = _guarded(reference_return=400.0, floor=0.5, start=600)  # floor 200, binding from step 600
    out = _iteration(hooks, 100.0, step=500)  # behind the floor, but before the start: + 0.1 * 0.8
    assert out == {"lagrange_multiplier": pytest.approx(2.08), "return_floor": pytest.approx(200.0)}
    out = _iteration(hooks, 100.0, step=600)  # from the start on: rolling 100, shortfall 0.5
    assert out["lagrange_multiplier"] == pytest.approx(2.08 * 0.5)
    assert hooks.metadata()["return_guard_start"] == 600
    # JSON writes 200000 as 2e5 too: a whole float is the whole number it is.
    two_e5 = LagrangianSettings(lagrange_return_floor=0.9, lagrange_reference="x", lagrange_guard_start=2e5)
    assert two_e5.lagrange_guard_start == 200000 and type(two_e5.lagrange_guard_start) is int
    for bad in (-1, 2.5, -2e5, math.inf, math.nan, True, "100"):
        with pytest.raises(ValueError, match="--lagrange-guard-start must be a whole number of steps >= 0"):
            LagrangianSettings(lagrange_return_floor=0.9, lagrange_reference="x", lagrange_guard_start=bad)
    with pytest.raises(ValueError, match="--lagrange-guard-start is the return guard's"):
        LagrangianSettings(lagrange_guard_start=100)


def test_a_run_whose_guard_would_start_after_its_last_iteration_is_refused(tmp_path):
    from helpers import small_population_config

    reference = _write_metrics(tmp_path / "ppo.csv", [(0, 100, 5.0)])
    settings = {"lagrange_return_floor": 0.9, "lagrange_reference": str(reference)}
    # 2048 steps in iterations of 1024: lambda set after step 1024 trains the second; after 2048, nothing
    late = small_population_config(tmp_path / "run", method="lagrangian", timesteps=2048,
                                   method_settings={**settings, "lagrange_guard_start": 1025})
    with pytest.raises(ValueError, match=r"--lagrange-guard-start 1025 is after step 1024, the last whose lambda "
                                         r"still trains \(the member has 2048 steps in iterations of 1024\)"):
        late.validate()
    small_population_config(tmp_path / "run", method="lagrangian", timesteps=2048,
                            method_settings={**settings, "lagrange_guard_start": 1024}).validate()


def test_the_guards_returns_travel_in_the_state_and_without_a_guard_nothing_changes():
    hooks = _guarded(reference_return=400.0)
    for r in (100.0, 200.0, 300.0, 400.0, 500.0, 600.0):
        _iteration(hooks, r)
    state = hooks.state_dict()
    assert state["recent_returns"] == [200.0, 300.0, 400.0, 500.0, 600.0]  # the success rule's 5
    restored = _guarded(reference_return=400.0)
    restored.load_state_dict(json.loads(json.dumps(state)))
    assert restored.rolling.value == hooks.rolling.value == 400.0 and restored.multiplier == hooks.multiplier
    plain = LagrangianHooks(threshold=1.0, settings=LagrangianSettings(lagrange_init=2.0, lagrange_lr=0.1))
    assert _iteration(plain, 0.0) == {"lagrange_multiplier": pytest.approx(2.08)}  # no floor column, no guard
    assert plain.state_dict() == {"lagrange_multiplier": pytest.approx(2.08)}
    assert RollingReturn([1, 2, 3, 4, 5, 6]).recent == [2.0, 3.0, 4.0, 5.0, 6.0]


@pytest.mark.slow
def test_a_guarded_run_logs_its_floor_and_a_reference_far_above_it_holds_lambda_down(tmp_path):
    reference = _write_metrics(tmp_path / "ppo.csv", [(0, 256, 1e6), (0, 1024, 1e6)])  # a PPO no learner can follow
    out = tmp_path / "run"
    args = [sys.executable, str(ROOT / "scripts" / "train_population.py"), "--method", "lagrangian",
            "--out", str(out), "--members", "2", "--timesteps", "1024", "--num-envs", "2", "--num-steps", "256",
            "--eval-episodes", "1", "--no-progress", "--num-minibatches", "2", "--update-epochs", "1",
            "--lagrange-init", "0.5", "--threshold", "5.0", "--lagrange-return-floor", "0.8",
            "--lagrange-reference", str(reference)]
    done = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    with open(out / "metrics.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["member"] == "1"]
    assert [float(r["return_floor"]) for r in rows] == [pytest.approx(8e5)] * 2
    # every short episode returns far below 8e5, so lambda shrinks instead of rising towards r0 = 5
    lambdas = [float(r["lagrange_multiplier"]) for r in rows]
    assert all(0 <= x < 0.5 for x in lambdas) and lambdas[1] <= lambdas[0]
    state = json.loads((out / "population" / "members" / "member_001" / "member.json").read_text())["metadata"]["method_state"]
    assert state["return_reference"] == str(reference) and state["return_floor_fraction"] == 0.8
    assert state["return_reference_sha256"] == hashlib.sha256(reference.read_bytes()).hexdigest()
    assert state["rolling_return"] < 8e5 and state["lagrange_multiplier"] == pytest.approx(lambdas[-1], rel=1e-5)
    saved = json.loads((out / "run_config.json").read_text())["method_settings"]
    assert saved["lagrange_return_floor"] == 0.8 and saved["lagrange_reference"] == str(reference)
    refused = subprocess.run([*args[:-2], "--out", str(tmp_path / "other")], capture_output=True, text=True, timeout=120)
    assert_one_line_error(refused, "--lagrange-return-floor needs --lagrange-reference")
    missing = subprocess.run([*args[:-1], str(tmp_path / "no-such-run"), "--out", str(tmp_path / "other")],
                             capture_output=True, text=True, timeout=120)
    assert_one_line_error(missing, "no-such-run: cannot read it (No such file")  # before anything trains
    assert not (tmp_path / "other").exists()


def test_the_guard_start_on_the_command_line_takes_a_whole_float_as_json_does(tmp_path, capsys):
    from agents.apps.train import build_parser, config_from_args

    parser = build_parser()
    base = ["--method", "lagrangian", "--out", str(tmp_path / "run"), "--lagrange-return-floor", "0.9",
            "--lagrange-reference", str(tmp_path / "ppo")]
    for typed, steps in (("2e5", 200000), ("200000", 200000), ("0", 0), ("1.5e3", 1500)):
        config = config_from_args(vars(parser.parse_args([*base, "--lagrange-guard-start", typed])))
        assert config.method_settings["lagrange_guard_start"] == steps
        assert type(config.method_settings["lagrange_guard_start"]) is int
    for typed, message in (("2.5", "expected a whole number of steps like 200000 or 2e5, got '2.5'"),
                           ("inf", "a whole number of steps like 200000 or 2e5, got 'inf'"),
                           ("nan", "a whole number of steps like 200000 or 2e5, got 'nan'"),
                           ("lots", "a whole number of steps like 200000 or 2e5, got 'lots'"),
                           ("-2e5", "expected a number of steps >= 0, got '-2e5'"),
                           ("-1", "expected a number of steps >= 0, got '-1'")):
        with pytest.raises(SystemExit):
            parser.parse_args([*base, f"--lagrange-guard-start={typed}"])  # "-2e5" alone reads as a flag
        err = capsys.readouterr().err
        assert "--lagrange-guard-start" in err and message in err, err
