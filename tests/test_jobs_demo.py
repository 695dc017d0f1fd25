"""run_demo: the main job as files, compared from the files."""

from __future__ import annotations

import pytest

from hil.drivers.link_config import load_link
from hil.jobs.demo import run_demo
from hil.jobs.linkbench import _with_channel
from hil.recording import read_recording


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_run_demo_writes_files_and_adaptive_wins(tmp_path):
    res = run_demo(tmp_path, a="balloons", b="vinyl_balls", c="sponges", rate_hz=1000.0,
                   duration_s=10.0, progress=False)
    for name in ("demo-a", "demo-b", "mrs-a", "mrs-b", "adaptive"):
        assert read_recording(tmp_path / f"{name}.mcap").stop_reason == "completed"
    r = res.rmse
    assert r["adaptive"]["rmse_true"] < 0.25 * min(r["mrs-a"]["rmse_true"], r["mrs-b"]["rmse_true"])
    assert [p.name for p in res.figures] == ["adaptive-response.png", "adaptive-alpha.png",
                                             "adaptive-estimates.png"]
    table = res.table()
    assert "adaptive.mcap" in table and f"{r['adaptive']['rmse_measured']:.5f}" in table


def test_channel_override():
    link = _with_channel(load_link("slcan-pty"), "/dev/pts/7")
    assert link.can.channel == "/dev/pts/7" and link.can.interface == "slcan"
    serial = _with_channel(load_link("serial-pty"), "socket://127.0.0.1:5000")
    assert serial.serial.url == "socket://127.0.0.1:5000"
