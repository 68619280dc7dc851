"""The lock (requirements/lock.txt) pins every package set-up installs, within pyproject's bounds."""

from __future__ import annotations

import re
import sys
import sysconfig
from importlib import metadata
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python 3.11+
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements" / "lock.txt"
HOLDS = ROOT / "requirements" / "holds.txt"
# Installed by pip or venv itself, or the project: not the lock's business.
NOT_LOCKED = {"pip", "ipd-zoo"}


def _pins(path: Path) -> dict[str, Version]:
    pins: dict[str, Version] = {}
    for number, line in enumerate(path.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        match = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)", line)
        assert match, f"{path.name}:{number}: {line!r} is not an exact pin NAME==VERSION"
        name = canonicalize_name(match[1])
        assert name not in pins, f"{path.name}:{number}: {name} pinned twice"
        pins[name] = Version(match[2])
    return pins


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def _all_requirements() -> list[Requirement]:
    project = _pyproject()["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in project["optional-dependencies"].values():
        reqs += [Requirement(r) for r in extra]
    return reqs


def _extras_installed_by_setup() -> set[str]:
    text = (ROOT / "scripts" / "extras.sh").read_text()
    match = re.search(r'IPD_ZOO_ALL_EXTRAS="([^"]+)"', text)
    assert match, "scripts/extras.sh names no IPD_ZOO_ALL_EXTRAS"
    return set(match[1].split(","))


def test_setup_installs_every_extra_of_the_pyproject():
    declared = set(_pyproject()["project"]["optional-dependencies"])
    assert _extras_installed_by_setup() == declared


def test_every_requirement_of_every_extra_is_pinned_within_its_bounds():
    pins = _pins(LOCK)
    for req in _all_requirements():
        name = canonicalize_name(req.name)
        assert name in pins, f"{req} (pyproject.toml) is not in the lock"
        assert req.specifier.contains(pins[name], prereleases=True), (
            f"the lock pins {name}=={pins[name]}, outside pyproject.toml's {req}"
        )


def test_the_holds_agree_with_the_lock():
    pins, holds = _pins(LOCK), _pins(HOLDS)
    for name, version in holds.items():
        assert pins.get(name) == version, f"holds.txt keeps {name}=={version}, the lock has {pins.get(name)}"


@pytest.mark.skipif(
    Path(sys.prefix).resolve() != (ROOT / ".venv").resolve(),
    reason="checks the project's own .venv made by scripts/setup.sh",
)
def test_the_project_environment_is_exactly_the_lock():
    pins = _pins(LOCK)
    wrong = []
    # The environment's own site-packages only: ray, once imported, puts its bundled copies of
    # psutil and colorama (ray/thirdparty_files) on sys.path, and those are ray's, not pip's.
    site = {sysconfig.get_paths()[key] for key in ("purelib", "platlib")}
    for dist in metadata.distributions(path=sorted(site)):
        name = canonicalize_name(dist.metadata["Name"])
        if name in NOT_LOCKED:
            continue
        installed = Version(dist.version)
        if name not in pins:
            wrong.append(f"{name}=={installed} is installed but not locked")
        elif Version(installed.public) != pins[name]:
            wrong.append(f"{name}=={installed} is installed, the lock says {pins[name]}")
    assert not wrong, "; ".join(sorted(wrong)) + " (rerun bash scripts/setup.sh)"
