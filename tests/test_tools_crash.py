"""SIGKILL a real `hil capture` process; the file reads back with at most 0.5 s missing."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest
from _recording_helpers import sigkill_once_recorded

from hil.recording import read_recording

ROOT = Path(__file__).resolve().parent.parent
RATE = 2000.0


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_sigkill_during_capture(tmp_path):
    out = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # --pace: the simulated bench runs at wall-clock speed, as a bench would
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.main", "capture", "position", "--sample", "balloons",
         "--pace", "--rate-hz", str(RATE), "--duration-s", "20", "-o", str(out)],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        # about 1.5 s of data on disk, then kill at an arbitrary point between flushes
        killed_at_ns = sigkill_once_recorded(proc, out, int(1.5 * RATE), timeout_s=150, then_s=0.37)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        rec = read_recording(out)
    assert rec.truncated and rec.stop_reason is None
    # pacing keeps simulated time at or behind wall time (one 50 ms block ahead at most),
    # so this bounds how much the killed process had computed
    started_ns = rec.metadata["created_unix_ns"]
    computed_s = (killed_at_ns - started_ns) / 1e9 + 0.05 + 0.05
    recovered_s = rec.n_samples / RATE
    print(f"recovered {recovered_s:.3f} s, computed at most {computed_s:.3f} s")
    assert recovered_s >= computed_s - 0.5, (recovered_s, computed_s)
    assert recovered_s > 1.5
    t = rec.t_s
    assert t[0] == 0.0 and (abs(t[1:] - t[:-1] - 1 / RATE) < 1e-9).all()  # no hole
    assert rec.metadata["mode"] == "position" and rec.metadata["sample"] == "balloons"
