"""--force covers every output (the bus log too); `hil report` rewrites its own figures."""

from __future__ import annotations

from pathlib import Path

import pytest

from tools.main import main

ROOT = Path(__file__).resolve().parent.parent
SCHED = ROOT / "tests" / "data" / "scheduler-lenient.toml"


def test_report_rewrites_its_own_figures_but_not_others(tmp_path, capsys):
    run = tmp_path / "a.mcap"
    assert main(["capture", "position", "--sample", "sponges", "--duration-s", "0.5",
                 "-o", str(run)]) == 0
    figs = tmp_path / "figs"
    assert main(["report", str(run), "--figures", str(figs)]) == 0
    png = figs / "a-response.png"
    first = png.stat().st_mtime_ns
    assert main(["report", str(run), "--figures", str(figs)]) == 0   # its own: rewritten
    assert png.stat().st_mtime_ns >= first
    # a file that is not this report's figure of this recording is kept
    other = figs / "a-alpha.png"
    other.write_bytes(b"not a figure of ours")
    capsys.readouterr()
    assert main(["report", str(run), "--figures", str(figs)]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"error: {other} already exists; pass --force to overwrite it"
    assert other.read_bytes() == b"not a figure of ours"
    assert main(["report", str(run), "--figures", str(figs), "--force"]) == 0
    assert other.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_force_covers_the_bus_log(tmp_path, capsys):
    log = tmp_path / "bus.asc"
    log.write_text("an older log\n")
    out = tmp_path / "a.mcap"
    args = ["capture", "position", "--sample", "sponges", "--link", "virtual", "--rate-hz",
            "1000", "--scheduler", str(SCHED), "--duration-s", "0.3", "-o", str(out),
            "--bus-log", str(log)]
    assert main(args) == 2
    assert "bus.asc already exists; pass --force" in capsys.readouterr().err
    assert log.read_text() == "an older log\n" and not out.exists()
    assert main([*args, "--force"]) == 0
    assert "an older log" not in log.read_text() and out.exists()


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_demo_over_the_virtual_link_as_its_help_says(tmp_path):
    """The `hil demo --help` example `--rate-hz 2000 --link virtual` (shortened)."""
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--rate-hz", "2000", "--link", "virtual",
                 "--duration-s", "1"]) == 0
    assert sorted(p.name for p in out.glob("*.mcap")) == [
        "adaptive.mcap", "demo-a.mcap", "demo-b.mcap", "mrs-a.mcap", "mrs-b.mcap"]
