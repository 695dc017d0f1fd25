"""The bus log of every CAN link the tools drive (the in-process virtual link, and a
separate ``hil sim-amp`` over slcan and over socketcand): read back by can.LogReader and
played by ``python -m can.player``, timestamps non-decreasing and on one time base (the
host's epoch clock when it saw each frame, both directions). A serial link has no CAN
frames: --bus-log is refused with one line."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import MessageType
from hil.runtime.simamp import SimAmpProcess
from tools.main import main

ROOT = Path(__file__).resolve().parent.parent
SCHED = ROOT / "tests" / "data" / "scheduler-lenient.toml"
COMMON = ["--rate-hz", "1000", "--scheduler", str(SCHED), "--watchdog-ms", "500"]


def _capture(link: list[str], out: Path, log: Path) -> int:
    return main(["capture", "position", "--sample", "sponges", *link, *COMMON,
                 "--duration-s", "0.3", "-o", str(out), "--bus-log", str(log)])


@pytest.mark.slow
@pytest.mark.timeout(300)
@pytest.mark.parametrize("link,suffix", [("virtual", ".asc"), ("slcan", ".blf"),
                                         ("socketcand", ".asc")])
def test_every_link_logs_one_monotonic_time_base_python_can_reads(tmp_path, link, suffix):
    log = tmp_path / f"bus{suffix}"
    t0 = time.time()
    if link == "virtual":
        assert _capture(["--link", "virtual"], tmp_path / "a.mcap", log) == 0
    else:
        with SimAmpProcess(link, rate_hz=1000.0, time_mode="lockstep") as amp:
            flags = (["--link", "slcan-pty", "--channel", amp.endpoint] if link == "slcan"
                     else ["--link", "socketcand", "--can-option",
                           f"port={amp.endpoint.rsplit(':', 1)[1]}"])
            assert _capture(flags, tmp_path / "a.mcap", log) == 0
    t1 = time.time()
    # ASC stores times after its header's start date: read them absolute
    kw = {"relative_timestamp": False} if suffix == ".asc" else {}
    frames = list(can.LogReader(str(log), **kw))
    times = [f.timestamp for f in frames]
    assert times == sorted(times)                       # monotonic (non-decreasing)
    # one time base: the host's epoch clock during the run, for sent and received frames
    # (ASC keeps its start time to the second: allow 1 s each side)
    assert t0 - 1.0 <= times[0] and times[-1] <= t1 + 1.0, (t0, times[0], times[-1], t1)
    tx = [f for f in frames if not f.is_rx and f.arbitration_id == can_id(MessageType.COMMAND, 1)]
    rx = [f for f in frames if f.is_rx and f.arbitration_id == can_id(MessageType.TELEMETRY, 1)]
    assert len(tx) >= 300 and len(rx) >= 300, (len(tx), len(rx))   # 0.3 s at 1 kHz
    # each direction on its own is monotonic too, and they interleave (not two bases
    # laid end to end): the first telemetry comes before the last command
    assert [f.timestamp for f in rx] == sorted(f.timestamp for f in rx)
    assert rx[0].timestamp < tx[-1].timestamp and tx[0].timestamp < rx[-1].timestamp
    out = subprocess.run([sys.executable, "-m", "can.player", "-i", "virtual", "-c", "x",
                          "-v", "--ignore-timestamps", str(log)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    played = [ln for ln in out.stdout.splitlines() if "ID:" in ln]
    assert len(played) == len(frames)


def test_a_serial_link_has_no_bus_log(tmp_path, capsys):
    with SimAmpProcess("serial", rate_hz=1000.0, time_mode="lockstep") as amp:
        rc = _capture(["--link", "serial-pty", "--channel", amp.endpoint],
                      tmp_path / "a.mcap", tmp_path / "bus.blf")
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "is a serial link" in err[0], err
    assert not (tmp_path / "bus.blf").exists() and not (tmp_path / "a.mcap").exists()
