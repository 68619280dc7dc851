"""Helpers for the command-line tests: one-line errors, Ctrl-C at a known point, leftovers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from ipd_zoo.fileio.atomic import TMP_PREFIX


def assert_one_line_error(done: subprocess.CompletedProcess, *fragments: str, status: int = 2) -> str:
    """The command exited with ``status``, printed exactly one stderr line (no traceback) naming ``fragments``."""
    assert done.returncode == status, (done.returncode, done.stderr[-3000:])
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def interrupt_when(argv: list[str], started: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run ``argv``, press Ctrl-C (SIGINT) as soon as a stdout line contains ``started``, wait for the end."""
    # A shell without job control starts background commands with SIGINT ignored, and Python
    # then never raises KeyboardInterrupt: give the command the default disposition, as a
    # terminal would, whatever launched the tests.
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    seen = []
    try:
        for line in proc.stdout:
            seen.append(line)
            if started in line:
                proc.send_signal(signal.SIGINT)
                break
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert any(started in line for line in seen), "".join(seen) + err
    return subprocess.CompletedProcess(argv, proc.returncode, "".join(seen) + out, err)


def leftovers(folder: Path) -> list[Path]:
    """Temporary files of an interrupted atomic write anywhere under ``folder``."""
    return [p for p in Path(folder).rglob("*") if p.name.startswith(TMP_PREFIX)] if Path(folder).exists() else []


PYTHON = sys.executable
