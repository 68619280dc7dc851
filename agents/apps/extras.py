"""Which optional dependencies (pyproject extras) a command needs, checked before it starts.

A command calls :func:`require` after parsing its arguments (so ``--help`` always works) and
before the work that needs the extra; a missing module is one line naming the extra to
install, e.g. ``ipd-report needs matplotlib: pip install 'ipd-zoo[report]'``, and exit status 2.
Modules are looked up, not imported, so the check costs nothing when they are there.
"""

from __future__ import annotations

import importlib.util
import sys
from typing import NoReturn

__all__ = ["EXTRAS", "missing", "require", "requirement_message"]

#: extra -> the modules it installs that commands import (module names, not package names).
EXTRAS: dict[str, tuple[str, ...]] = {
    "train": ("torch", "tqdm", "tensorboard", "threadpoolctl"),
    "report": ("matplotlib",),
    "render": ("imageio", "imageio_ffmpeg", "matplotlib"),
    "grid": ("ray",),
}

#: module name -> the name pip knows it by, where they differ.
_PACKAGE_NAMES = {"imageio_ffmpeg": "imageio-ffmpeg"}


def missing(*modules: str) -> list[str]:
    """The modules of ``modules`` that cannot be imported here (in the order given).

    :param modules: top-level module names, e.g. ``"matplotlib"``.
    """
    absent = []
    for name in modules:
        try:
            found = importlib.util.find_spec(name) is not None
        except (ImportError, ValueError):  # a broken install, or a module blocked in sys.modules
            found = False
        if not found:
            absent.append(name)
    return absent


def requirement_message(prog: str, extra: str, modules: list[str]) -> str:
    """The one line saying that ``prog`` needs ``modules`` from ``extra``.

    :param prog: the command's name, e.g. ``"ipd-report"``.
    :param extra: the pyproject extra that installs the modules.
    :param modules: the missing module names.
    """
    names = ", ".join(_PACKAGE_NAMES.get(m, m) for m in modules)
    return f"{prog} needs {names}: pip install 'ipd-zoo[{extra}]'"


def require(prog: str, extra: str, *modules: str) -> None:
    """Exit with status 2 and one line on stderr unless every module of ``extra`` is installed.

    :param prog: the command's name, used in the message.
    :param extra: a key of :data:`EXTRAS`.
    :param modules: the modules to check (default: all of the extra's).
    :raises SystemExit: status 2 when any is missing.
    """
    absent = missing(*(modules or EXTRAS[extra]))
    if absent:
        _exit(f"{prog}: error: {requirement_message(prog, extra, absent)}")


def _exit(line: str) -> NoReturn:
    print(line, file=sys.stderr)
    raise SystemExit(2)
