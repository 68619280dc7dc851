"""benchmarks/ppo_seed_screen.py --compare: seed by seed, and as two samples."""

from __future__ import annotations

import json
from pathlib import Path

from helpers import load_script

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "ppo_seed_screen.py"


def _load():
    return load_script(SCRIPT)


def _population(out: Path, name: str, seed: int, returns: list[float]) -> None:
    run = out / f"{name}-s{seed}"
    run.mkdir(parents=True)
    members = [{"seed": seed * 1000 + i, "eval_return_mean": r} for i, r in enumerate(returns)]
    (run / "summary.json").write_text(json.dumps({"members": members}))


def test_a_steady_gain_is_above_seed_by_seed_and_not_as_two_samples(tmp_path, capsys):
    # Every seed gains 10 over a reference that spreads widely between seeds: the paired
    # differences are all +10, while the two samples overlap almost wholly.
    base = [1000.0, 3000.0, 2000.0, 3500.0, 1500.0]
    _population(tmp_path, "ref", 2, base)
    _population(tmp_path, "ref", 3, [b + 200 for b in base])
    _population(tmp_path, "new", 2, [b + 10 for b in base])
    _population(tmp_path, "new", 3, [b + 210 for b in base])
    _load().compare("new", "ref", tmp_path, bar=2500)
    lines = capsys.readouterr().out.splitlines()
    assert lines[-2].startswith("  mean difference +10 [+10, +10]") and lines[-2].endswith(": above")
    assert lines[-1].startswith("  as two samples: +10 [") and lines[-1].endswith(": indistinguishable")
