"""``scripts/setup.sh``: IPD_ZOO_EXTRAS picks the extras, and set-up says what it installs.

The script runs in a copy of the project whose ``.venv/bin/python`` is a stub that records
its arguments (and ``ldconfig`` a stub listing a GL library), so nothing is downloaded.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ALL = "train,report,test,bench,rllib,torchrl,tianshou,sb3,render,grid"


def _stub(path: Path, body: str) -> None:
    path.write_text("#!/usr/bin/env bash\n" + body)
    path.chmod(path.stat().st_mode | stat.S_IEXEC)


@pytest.fixture
def project(tmp_path) -> Path:
    copy = tmp_path / "project"
    (copy / "scripts").mkdir(parents=True)
    for name in ("setup.sh", "extras.sh", "unlocked_packages.py"):
        shutil.copy(ROOT / "scripts" / name, copy / "scripts")
    shutil.copy(ROOT / "pyproject.toml", copy)
    (copy / "requirements").mkdir()
    shutil.copy(ROOT / "requirements" / "lock.txt", copy / "requirements")
    (copy / ".venv" / "bin").mkdir(parents=True)
    _stub(copy / ".venv" / "bin" / "python", f'echo "$*" >> {tmp_path / "calls"}\n')  # "import torch" succeeds
    (tmp_path / "bin").mkdir()
    _stub(tmp_path / "bin" / "ldconfig", 'echo "libOSMesa.so.8 (libc6,x86-64) => /lib/libOSMesa.so.8"\n')
    return copy


def _setup(project: Path, extras: str | None) -> tuple[subprocess.CompletedProcess, list[str]]:
    env = {**os.environ, "PATH": f"{project.parent / 'bin'}:{os.environ['PATH']}"}
    env.pop("IPD_ZOO_EXTRAS", None)
    if extras is not None:
        env["IPD_ZOO_EXTRAS"] = extras
    done = subprocess.run(["bash", str(project / "scripts" / "setup.sh")], capture_output=True, text=True,
                          env=env, timeout=60)
    calls = (project.parent / "calls").read_text().splitlines() if (project.parent / "calls").exists() else []
    return done, calls


@pytest.mark.parametrize("extras, target, said", [
    (None, f".[{ALL}]", "extras: " + ALL), ("all", f".[{ALL}]", "2.4 GB"),
    ("train,report", ".[train,report]", "extras: train,report"), ("none", ".", "extras: none"),
])
def test_extras_are_chosen_and_announced(project, extras, target, said):
    done, calls = _setup(project, extras)
    assert done.returncode == 0, done.stderr
    installs = [c for c in calls if c.startswith("-m pip install")]
    assert installs and installs[-1].endswith(f"-c requirements/lock.txt -e {target}"), calls
    assert said in done.stdout and "may take" in done.stdout, done.stdout
    # Rerun with the same choice: nothing to install; another choice installs again.
    again, calls_again = _setup(project, extras)
    assert again.returncode == 0 and len(calls_again) == len(calls) + 1  # only the "import torch" probe
    # An extra not installed yet installs again; then a choice within what is installed does not.
    other, calls_other = _setup(project, "bench" if extras in ("none", "train,report") else "bench,train")
    if extras in ("none", "train,report"):
        assert [c for c in calls_other if c.startswith("-m pip install")][-1] != installs[-1]
    else:  # every extra is installed already
        assert len(calls_other) == len(calls_again) + 1, calls_other
    within, calls_within = _setup(project, "bench")
    assert len(calls_within) == len(calls_other) + 1, calls_within


def test_the_main_jobs_fewer_extras_after_the_full_set_up_install_nothing(project):
    _setup(project, None)
    done, calls = _setup(project, "train,report,render")
    assert done.returncode == 0, done.stderr
    project_installs = [c for c in calls if c.startswith("-m pip install") and " -e " in c]
    assert len(project_installs) == 1, calls  # the full set-up's; the main job's choice added none
