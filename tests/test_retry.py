"""``--retry-below``: a member that misses the bar is trained again from a fresh seed; the first
attempt that reaches it is kept, else the best; every missed attempt is on record, and a run
killed at any point resumes to the same members."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from agents.apps.train import main
from agents.learn.ppo import PPO
from agents.runs.attempts import AttemptLog
from agents.runs.run_dir import RunDirectoryError
from agents.training.seeds import attempt_seed, member_seed
from ipd_zoo import Population

#: 2 members of 2 iterations of 2 x 128 steps (the method: plain PPO, so members are independent).
FLAGS = ["--method", "ppo", "--members", "2", "--timesteps", "512", "--num-envs", "2", "--num-steps", "128",
         "--eval-episodes", "1", "--no-progress", "--ppo", '{"num_minibatches": 2, "update_epochs": 1}']


def _members(out: Path) -> list[dict]:
    return [m.metadata for m in Population(out / "population", create=False)]


def _metrics(out: Path) -> list[dict[str, str]]:
    with (out / "metrics.csv").open() as f:
        return list(csv.DictReader(f))


def _attempts(out: Path, name: str) -> list[dict]:
    return AttemptLog(out / "attempts").missed(name)


def test_attempt_seeds_keep_the_first_and_differ_after():
    seeds = [attempt_seed(member_seed(0, 1), a) for a in range(4)]
    assert seeds[0] == 1 and len(set(seeds)) == 4
    assert attempt_seed(1, 2) == attempt_seed(1, 2)  # a resumed run draws the same seeds
    assert all(0 <= s < 2**31 * 1000 for s in seeds)


def test_without_the_flag_nothing_changes(tmp_path):
    plain, retried = tmp_path / "plain", tmp_path / "retried"
    assert main(["--out", str(plain), *FLAGS]) == 0
    assert main(["--out", str(retried), *FLAGS, "--retry-below=-1e9"]) == 0  # every attempt reaches it
    strip = ("sps",)
    assert [{k: v for k, v in r.items() if k not in strip} for r in _metrics(plain)] == \
           [{k: v for k, v in r.items() if k not in strip} for r in _metrics(retried)]
    assert [m["final_return"] for m in _members(plain)] == [m["final_return"] for m in _members(retried)]
    assert all("attempt" not in m for m in _members(plain))
    assert [(m["attempt"], m["missed_attempts"]) for m in _members(retried)] == [(0, []), (0, [])]
    assert not (retried / "attempts").exists()


def test_every_attempt_missing_keeps_the_best_and_records_the_others(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["--out", str(out), *FLAGS, "--retry-below", "1e9", "--attempts", "3"]) == 0
    log = capsys.readouterr().out
    for index, member in enumerate(_members(out)):
        name = f"member_{index:03d}"
        seeds = [attempt_seed(member_seed(0, index), a) for a in range(3)]
        # all three were trained; the kept one is the best of the three, and the other two are on record
        returns = {member["attempt"]: member["final_return"],
                   **{m["attempt"]: m["eval_return"] for m in member["missed_attempts"]}}
        assert sorted(returns) == [0, 1, 2] and member["final_return"] == max(returns.values())
        assert member["seed"] == seeds[member["attempt"]]
        assert [m["seed"] for m in member["missed_attempts"]] == [seeds[m["attempt"]] for m in member["missed_attempts"]]
        # metrics.csv holds the kept attempt's rows only, the others are in attempts/
        rows = [r for r in _metrics(out) if r["member"] == str(index)]
        assert [r["iteration"] for r in rows] == ["1", "2"]
        for missed in member["missed_attempts"]:
            kept = AttemptLog(out / "attempts").rows(name, missed["attempt"]).decode().splitlines()
            assert len(kept) == 3 and kept[1].startswith(f"{index},1,")
        assert "every attempt missed" in log
    # the run is finished: the same command trains nothing more
    assert main(["--out", str(out), *FLAGS, "--retry-below", "1e9", "--attempts", "3"]) == 0
    assert "member_001: already in the store, skipped" in capsys.readouterr().out


def test_a_run_killed_between_attempts_resumes_to_the_same_members(tmp_path, monkeypatch):
    flags = [*FLAGS, "--retry-below", "1e9", "--attempts", "2"]
    whole = tmp_path / "whole"
    assert main(["--out", str(whole), *flags]) == 0
    # Ctrl-C in the first iteration of member 0's second attempt (its first attempt is on record)
    original, calls = PPO.train_iteration, {"n": 0}

    def interrupted(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    cut = tmp_path / "cut"
    monkeypatch.setattr(PPO, "train_iteration", interrupted)
    assert main(["--out", str(cut), *flags]) != 0
    assert [m["attempt"] for m in _attempts(cut, "member_000")] == [0]
    assert not [r for r in _metrics(cut) if r["member"] == "0"]  # set aside, not left in metrics.csv
    monkeypatch.setattr(PPO, "train_iteration", original)
    assert main(["--out", str(cut), *flags]) == 0
    assert [_timeless(m) for m in _members(cut)] == [_timeless(m) for m in _members(whole)]


def _timeless(metadata: dict) -> dict:
    """A member's record without what the clock sets (its own and its missed attempts' wall times)."""
    kept = {k: v for k, v in metadata.items() if k not in ("wall_time_s", "selection_time_s", "versions")}
    kept["missed_attempts"] = [{k: v for k, v in m.items() if k != "wall_time_s"} for m in metadata["missed_attempts"]]
    return kept


def test_a_corrupt_attempt_record_is_named(tmp_path):
    out = tmp_path / "run"
    (out / "attempts").mkdir(parents=True)
    (out / "attempts" / "member_000.json").write_text(json.dumps([{"attempt": 1}]))
    with pytest.raises(RunDirectoryError, match="member_000.json"):
        AttemptLog(out / "attempts").missed("member_000")


@pytest.mark.parametrize("flags, fragment", [(["--attempts", "0"], "--attempts must be positive"),
                                             (["--retry-below", "nan"], "--retry-below must be a finite number")])
def test_bad_retry_flags_are_one_line(tmp_path, capsys, flags, fragment):
    assert main(["--out", str(tmp_path / "run"), *FLAGS, *flags]) == 2
    assert fragment in capsys.readouterr().err
