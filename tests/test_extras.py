"""Every console script answers ``--help`` without its extra, and names the extra when it is needed.

The quick tests hide the extras' modules from a fresh interpreter (``sys.modules[name] = None``);
the slow one builds a plain virtual environment with only the base dependencies, as
``pip install -e .`` leaves it, and runs the installed commands themselves.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from agents.apps.extras import EXTRAS, missing, requirement_message

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
#: every console script answers --help without its extra (the training ones: torch loads after parsing)
LIGHT = ("ipd-watch", "ipd-report", "ipd-evaluate", "ipd-plot", "ipd-summarise")
TRAINING = {"ipd-train-population": "train_population", "ipd-reproduce": "ipd-reproduce"}  # command -> its prog
HIDDEN = sorted({m for modules in EXTRAS.values() for m in modules} | {"pygame"})

RUN_HIDDEN = """
import sys
for name in {hidden!r}:
    sys.modules[name] = None  # importing any of them now raises ImportError, as if not installed
module, func = {target!r}.split(":")
sys.argv = [{command!r}, *{args!r}]
import importlib
sys.exit(getattr(importlib.import_module(module), func)())
"""


def _without_extras(command: str, *args: str) -> subprocess.CompletedProcess:
    code = RUN_HIDDEN.format(hidden=HIDDEN, target=SCRIPTS[command], command=command, args=list(args))
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)


def test_the_new_commands_are_installed():
    for command in ("ipd-evaluate", "ipd-plot", "ipd-summarise", *LIGHT):
        assert command in SCRIPTS, command


@pytest.mark.parametrize("command", LIGHT)
def test_help_needs_no_extra(command):
    done = _without_extras(command, "--help")
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"usage: {command}" in done.stdout


@pytest.mark.parametrize("command", TRAINING)
def test_training_help_needs_no_extra(command):
    done = _without_extras(command, "--help")
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"usage: {TRAINING[command]}" in done.stdout and "--seed" in done.stdout


@pytest.mark.parametrize("command", TRAINING)
def test_training_without_torch_is_one_line_naming_the_extra(command, tmp_path):
    args = ["--out", str(tmp_path / "run")] + (["--tasks", "Hopper-v5"] if command == "ipd-reproduce" else [])
    done = _without_extras(command, *args)
    prog = TRAINING[command]
    assert done.returncode == 2, done.stderr[-2000:]
    assert done.stderr.strip().splitlines() == [
        f"{prog}: error: {prog} needs torch, tqdm, tensorboard, threadpoolctl: pip install 'ipd-zoo[train]'"]
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize(
    "command, args, extra, module",
    [("ipd-report", ["runs"], "report", "matplotlib"), ("ipd-plot", ["runs"], "report", "matplotlib"),
     ("ipd-watch", ["store"], "render", "matplotlib, imageio-ffmpeg")],
)
def test_a_missing_extra_is_one_line_naming_it(command, args, extra, module, tmp_path):
    done = _without_extras(command, *[str(tmp_path / a) for a in args])
    assert done.returncode == 2, done.stderr[-2000:]
    lines = done.stderr.strip().splitlines()
    assert lines == [f"{command}: error: {command} needs {module}: pip install 'ipd-zoo[{extra}]'"], done.stderr
    assert not any(tmp_path.iterdir())


def test_missing_and_the_message():
    assert missing("json", "no_such_module_ipd") == ["no_such_module_ipd"]
    assert requirement_message("ipd-watch", "render", ["imageio_ffmpeg"]) == (
        "ipd-watch needs imageio-ffmpeg: pip install 'ipd-zoo[render]'")


# ---------------------------------------------------------------------------------------- a real bare install
def _base_requirements() -> list[str]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]


@pytest.fixture(scope="module")
def bare_venv(tmp_path_factory) -> Path:
    """A plain venv (no system site-packages) with the project and only its base dependencies."""
    venv = tmp_path_factory.mktemp("bare") / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet", "--disable-pip-version-check"]
    for step in (pip + _base_requirements(), pip + ["--no-deps", "-e", str(ROOT)]):
        done = subprocess.run(step, capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, f"{' '.join(step)}: {done.stderr[-2000:]}"
    return venv


def _installed(venv: Path, command: str, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # the venv's own install, nothing else
    return subprocess.run([str(venv / "bin" / command), *args], capture_output=True, text=True, timeout=300,
                          env=env, cwd=venv)


@pytest.mark.slow  # builds a venv and installs numpy, gymnasium, mujoco and pettingzoo (a minute or two)
def test_a_bare_install_answers_help_and_names_extras(bare_venv, tmp_path):
    for command in LIGHT:
        done = _installed(bare_venv, command, "--help")
        assert done.returncode == 0, f"{command}: {done.stderr[-2000:]}"
    done = _installed(bare_venv, "ipd-report", str(tmp_path / "runs"))
    assert done.returncode == 2 and done.stderr.strip().splitlines() == [
        "ipd-report: error: ipd-report needs matplotlib: pip install 'ipd-zoo[report]'"], done.stderr


@pytest.mark.slow
@pytest.mark.parametrize("command", list(TRAINING))
def test_a_bare_install_answers_help_for_training(bare_venv, command):
    done = _installed(bare_venv, command, "--help")
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"usage: {TRAINING[command]}" in done.stdout
