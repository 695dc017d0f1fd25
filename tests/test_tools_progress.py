"""Live progress: drawn on a terminal (a real pseudo-terminal here), quiet on a pipe."""

from __future__ import annotations

import os
import pty
import select
import subprocess
import sys
from pathlib import Path

import pytest

from hil.runtime.config import load_safety_config

ROOT = Path(__file__).resolve().parent.parent
ARGS = ["-m", "tools.main", "capture", "position", "--sample", "balloons", "--pace",
        "--rate-hz", "1000", "--duration-s", "1.5"]


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200", "TERM": "xterm"}


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_progress_on_a_terminal(tmp_path):
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, *ARGS, "-o", str(tmp_path / "p.mcap")], cwd=ROOT,
                            env=_env(), stdout=slave, stderr=slave, stdin=subprocess.DEVNULL)
    os.close(slave)
    out = b""
    try:
        while True:
            r, _, _ = select.select([master], [], [], 60)
            if not r:
                break
            try:
                chunk = os.read(master, 4096)
            except OSError:   # EIO: the child closed the terminal
                break
            if not chunk:
                break
            out += chunk
    finally:
        proc.wait(timeout=60)
        os.close(master)
    text = out.decode(errors="replace")
    assert proc.returncode == 0, text
    # elapsed / duration, achieved rate, alpha, K estimate, force against its limit
    assert "capture position on balloons:" in text
    assert "/1.50 s" in text and "rate" in text and "(loop 1000)" in text
    limit = load_safety_config().limits.force_limit_nm
    assert "alpha_A" in text and "N m/rad" in text and f"/ limit {limit:g})" in text
    assert "captured 1500 samples" in text


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_quiet_when_not_a_terminal(tmp_path):
    res = subprocess.run([sys.executable, *ARGS, "-o", str(tmp_path / "q.mcap")], cwd=ROOT,
                         env=_env(), capture_output=True, text=True, timeout=100)
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines() == [res.stdout.strip()]
    assert res.stdout.startswith("captured 1500 samples") and "alpha_A" not in res.stdout
    assert res.stderr == ""
