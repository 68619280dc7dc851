"""``--threshold auto`` is measured once and reused on resume, as long as the ``--peers-from``
store holds the same members: migrating the store to a new format keeps the cache valid,
changing its members does not."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from cli_helpers import assert_one_line_error
from test_cli import TINY
from test_store_safety import migrate_cli, to_format_1

ROOT = Path(__file__).resolve().parents[1]


def _train(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "scripts/train_population.py", *TINY, *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture
def reference(tmp_path) -> Path:
    """A finished two-member plain-PPO run; its store is the reference."""
    done = _train("--method", "ppo", "--members", "2", "--out", str(tmp_path / "ppo"))
    assert done.returncode == 0, done.stderr[-2000:]
    return tmp_path / "ppo" / "population"


def _auto(reference: Path, out: Path) -> subprocess.CompletedProcess:
    return _train("--method", "ipd", "--threshold", "auto", "--peers-from", str(reference), "--out", str(out))


@pytest.mark.slow  # three small trainings (~30 s on a busy machine)
def test_a_migrated_store_keeps_the_threshold_measured_before(reference, tmp_path):
    out = tmp_path / "ipd"
    first = _auto(reference, out)
    assert first.returncode == 0, first.stderr[-2000:]
    cache = out / "auto_threshold.json"
    measured = json.loads(cache.read_text())
    # The run measured r0 while the store was in format 1 (an older version wrote the cache: the
    # manifest's sha256); then the store was migrated. Resuming must reuse that r0.
    to_format_1(reference)
    old_checksum = hashlib.sha256((reference / "manifest.json").read_bytes()).hexdigest()
    cache.write_text(json.dumps({"threshold": measured["threshold"], "peers_from": str(reference),
                                 "store_checksum": old_checksum, "quantile": 0.25}))
    migrated = migrate_cli(reference)
    assert migrated.returncode == 0, migrated.stderr
    again = _auto(reference, out)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "member_000: already in the store" in again.stdout
    # Today's cache (members' names and weights digests) survives a migration round trip too.
    cache.write_text(json.dumps(measured))
    to_format_1(reference)
    assert migrate_cli(reference).returncode == 0
    assert _auto(reference, out).returncode == 0


@pytest.mark.slow
def test_a_store_with_other_members_is_refused(reference, tmp_path):
    out = tmp_path / "ipd"
    assert _auto(reference, out).returncode == 0
    grown = _train("--method", "ppo", "--members", "3", "--out", str(reference.parent))
    assert grown.returncode == 0, grown.stderr[-2000:]
    before = sorted(p.name for p in out.iterdir())
    done = _auto(reference, out)
    assert_one_line_error(done, f"--peers-from {str(reference)!r} changed since this run measured its threshold")
    assert sorted(p.name for p in out.iterdir()) == before
