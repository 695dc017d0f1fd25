"""``hil demo``, the README's first command, through the installed console script.

Short settings (1 kHz, 3 s) keep it to ~20 s; the full-length job is bench/bench_demo_job.py.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from hil.recording import read_recording

HIL = Path(sys.executable).with_name("hil")  # what `pip install -e .` puts beside the interpreter
SHORT = ["--rate-hz", "1000", "--duration-s", "3"]
FILES = ("demo-a", "demo-b", "mrs-a", "mrs-b", "adaptive")


def _hil(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(HIL), *args], cwd=cwd, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "MPLBACKEND": "Agg"})


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_hil_demo_through_its_cli_writes_files_and_prints_the_comparison(tmp_path):
    assert HIL.is_file(), f"{HIL} missing: install the package (pip install -e .)"
    out = tmp_path / "out" / "demo"
    p = _hil("demo", "--out", str(out), *SHORT, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    for name in FILES:
        assert read_recording(out / f"{name}.mcap").stop_reason == "completed"
    for fig in ("adaptive-response.png", "adaptive-alpha.png", "adaptive-estimates.png"):
        assert (out / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "demo-summary.json").read_text())
    r = summary["rmse"]
    # the printed comparison is the one in the summary, and the method wins it: measured
    # 0.0136 rad (adaptive) against 0.159 / 0.176 rad (MRS with A / B) on the truth
    mean_mrs = (r["mrs-a"]["rmse_true"] + r["mrs-b"]["rmse_true"]) / 2
    reduction = 100 * (1 - r["adaptive"]["rmse_true"] / mean_mrs)
    assert summary["reduction_vs_mean_mrs_percent"] == pytest.approx(reduction)
    assert f"proposed vs mean MRS: {reduction:.0f}% lower RMSE (ground truth)" in p.stdout
    assert r["adaptive"]["rmse_true"] < 0.25 * min(r["mrs-a"]["rmse_true"], r["mrs-b"]["rmse_true"])
    row = re.search(r"^adaptive\s+adaptive\.mcap\s+([0-9.]+)\s+([0-9.]+)", p.stdout, re.M)
    assert row and float(row.group(2)) == pytest.approx(r["adaptive"]["rmse_true"], abs=5e-6)
    assert summary["rate_hz"] == 1000.0 and summary["samples"] == {"A": "balloons", "B": "vinyl_balls",
                                                                    "C": "sponges"}

    # again without --force: one line, exit 2, nothing overwritten
    before = {f: (out / f"{f}.mcap").stat().st_mtime_ns for f in FILES}
    p = _hil("demo", "--out", str(out), *SHORT, cwd=tmp_path)
    assert p.returncode == 2
    assert p.stderr.strip() == f"error: {out / 'demo-a.mcap'} already exists; pass --force to overwrite it"
    assert {f: (out / f"{f}.mcap").stat().st_mtime_ns for f in FILES} == before


def test_hil_demo_bad_sample_is_one_line_and_exit_2(tmp_path):
    p = _hil("demo", "--out", str(tmp_path / "o"), "--c", "marshmallow", cwd=tmp_path)
    assert p.returncode == 2
    assert p.stderr.startswith("error: unknown sample 'marshmallow' for C; known: balloons")
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())
