"""Print the installed distributions that a lock file does not name (for scripts/setup.sh).

    python scripts/unlocked_packages.py requirements/lock.txt

pip, setuptools' own bootstrap and the project itself are never reported.
"""

from __future__ import annotations

import re
import sys
from importlib import metadata


def _canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def unlocked(lock_text: str) -> list[str]:
    """The installed distributions whose names do not appear in ``lock_text``."""
    locked = {_canonical(line.split("==", 1)[0]) for line in lock_text.splitlines()
              if line.strip() and not line.lstrip().startswith("#")}
    keep = locked | {"pip", "ipd-zoo"}
    names = {_canonical(d.metadata["Name"]) for d in metadata.distributions()}
    return sorted(names - keep)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: unlocked_packages.py LOCK_FILE")
    with open(sys.argv[1]) as f:
        print(" ".join(unlocked(f.read())))
