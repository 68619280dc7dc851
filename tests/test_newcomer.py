"""A newcomer's mistakes get one-line answers: opening a store that is not there, pointing the
scripts at the wrong folder, asking for nothing. Each error comes from the real command line
(exit status 2, one line on stderr) and creates nothing. Also: every flag has help, plots tell
members apart and land in the run directory, and the external-peers example is reproducible."""

from __future__ import annotations

import argparse
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import ipd_zoo
from ipd_zoo import Population, PopulationError

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"
BENCH_RUN = ROOT / "benchmarks" / "data" / "ipd-default" / "Hopper-ipd-default"  # summary.json + metrics.csv


def _run(script: str, *args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPTS / script), *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


def _one_line_error(done: subprocess.CompletedProcess, *fragments: str) -> str:
    assert done.returncode == 2, (done.returncode, done.stderr)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def _tree(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*"))


@pytest.fixture
def run_dir(tmp_path, make_mlp) -> Path:
    """A run directory holding a two-member store (untrained), as a training run lays it out."""
    run = tmp_path / "runs" / "hopper"
    store = Population(run / "population", task="Hopper-v5", create=True)
    for i in range(2):
        store.freeze(make_mlp(i, 11, 3, hidden=(8,)))
    return run


# ---------------------------------------------------------------------- the store
def test_opening_a_missing_store_is_an_error_and_creates_nothing(tmp_path):
    typo = tmp_path / "runs" / "typo" / "population"
    with pytest.raises(PopulationError, match="no population store at .*typo/population.*create=True"):
        Population(typo)
    with pytest.raises(FileNotFoundError):  # the same error, for code that catches the OS kind
        Population(typo)
    assert not (tmp_path / "runs").exists()
    made = Population(typo, create=True)
    assert made.path == typo and len(made) == 0 and (typo / "manifest.json").is_file()
    assert len(Population(typo)) == 0  # now it exists, reading works


def test_a_run_directory_gets_a_hint(run_dir):
    before = _tree(run_dir)
    with pytest.raises(ipd_zoo.PopulationError, match=f"did you mean {run_dir / 'population'}"):
        ipd_zoo.Population(run_dir)
    assert _tree(run_dir) == before


def test_a_store_that_lost_its_manifest_is_called_damaged(run_dir):
    store = run_dir / "population"
    (store / "manifest.json").unlink()
    with pytest.raises(PopulationError, match=r"manifest.json is missing, but .*member_000.*damaged"):
        Population(store)
    assert not (store / "manifest.json").exists()  # not recreated behind the user's back


# ---------------------------------------------------------------------- evaluate_population.py
def test_evaluate_on_a_run_directory_hints_at_its_store(run_dir):
    before = _tree(run_dir)
    _one_line_error(_run("evaluate_population.py", str(run_dir)), f"did you mean {run_dir / 'population'}")
    assert _tree(run_dir) == before


def test_evaluate_on_a_missing_path(tmp_path):
    missing = tmp_path / "nowhere"
    _one_line_error(_run("evaluate_population.py", str(missing)), "no population store at", str(missing))
    assert not missing.exists()


@pytest.mark.parametrize("episodes", ["0", "two"])
def test_evaluate_needs_at_least_one_episode(run_dir, episodes):
    _one_line_error(_run("evaluate_population.py", str(run_dir / "population"), "--episodes", episodes), "--episodes")


def test_evaluate_refuses_an_empty_store_and_a_missing_json_folder(tmp_path, run_dir):
    empty = Population(tmp_path / "empty", create=True).path
    _one_line_error(_run("evaluate_population.py", str(empty)), "holds no members")
    _one_line_error(_run("evaluate_population.py", str(run_dir / "population"), "--json", str(tmp_path / "no" / "x.json")),
                    "--json")
    assert not (tmp_path / "no").exists()


# ---------------------------------------------------------------------- plot_population.py
def test_plot_without_summary_is_one_line_and_writes_nothing(run_dir):
    before = _tree(run_dir)
    _one_line_error(_run("plot_population.py", str(run_dir)), "has no summary.json")
    _one_line_error(_run("plot_population.py", str(run_dir / "population")), "has no summary.json")
    assert _tree(run_dir) == before


def test_plot_tells_members_apart_and_writes_into_the_run(tmp_path, monkeypatch):
    import json

    import matplotlib.pyplot as plt
    from matplotlib.colors import to_hex

    run = tmp_path / "hopper-ipd"
    shutil.copytree(BENCH_RUN, run)
    summary = json.loads((run / "summary.json").read_text())
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")  # the default output must not follow the current directory
    monkeypatch.setattr(sys, "argv", ["plot_population.py", str(run)])
    plt.close("all")
    runpy.run_path(str(SCRIPTS / "plot_population.py"), run_name="__main__")
    assert (run / "population.png").read_bytes()[:4] == b"\x89PNG"
    assert list((tmp_path / "elsewhere").iterdir()) == []

    scatter = plt.gcf().axes[0]
    points = [c for c in scatter.collections if len(c.get_offsets())]
    colours = {to_hex(c.get_facecolor()[0]) for c in points}
    assert len(points) == len(summary["members"]) == len(colours)  # one colour per member
    labels = {t.get_text() for t in scatter.texts}
    assert labels == {f"m{m['index']}" for m in summary["members"]}
    r0_lines = [line for line in scatter.get_lines() if list(line.get_xdata()) == [summary["threshold"]] * 2]
    assert r0_lines, "no vertical line at the run's threshold"
    plt.close("all")


# ---------------------------------------------------------------------- every flag has help
class _Captured(Exception):
    def __init__(self, parser: argparse.ArgumentParser):
        self.parser = parser


@pytest.mark.parametrize("script", ["evaluate_population.py", "plot_population.py", "watch.py"])
def test_every_flag_has_help(script, monkeypatch):
    def capture(self, *args, **kwargs):
        raise _Captured(self)

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", capture)
    monkeypatch.setattr(sys, "argv", [script])
    with pytest.raises(_Captured) as caught:
        runpy.run_path(str(SCRIPTS / script), run_name="__main__")
    actions = [a for a in caught.value.parser._actions if not isinstance(a, argparse._HelpAction)]
    assert actions
    for action in actions:
        assert action.help and action.help.strip(), f"{script}: {action.option_strings or action.dest} has no help"


# ---------------------------------------------------------------------- examples
@pytest.mark.slow  # two 1000-step HalfCheetah episodes in fresh interpreters
def test_external_peers_example_is_reproducible_at_the_default_threshold():
    from agents.training import default_threshold

    runs = [subprocess.run([sys.executable, str(ROOT / "examples" / "external_peers.py")], capture_output=True,
                           text=True, timeout=300) for _ in range(2)]
    for done in runs:
        assert done.returncode == 0, done.stderr[-2000:]
    assert runs[0].stdout == runs[1].stdout
    assert f"r0 = {default_threshold('HalfCheetah-v5'):g}:" in runs[0].stdout
