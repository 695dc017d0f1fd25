"""``hil monitor`` beside a capture on the same simulated socketcand daemon: the monitor
(a second client, listening) sees both directions of the run while ``hil capture`` (the
controlling client) runs to completion."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.runtime.simamp import SimAmpProcess
from tools.main import main

ROOT = Path(__file__).resolve().parent.parent
SCHED = ROOT / "tests" / "data" / "scheduler-lenient.toml"


def _connected(port: int) -> bool:
    """An ESTABLISHED loopback connection to ``port`` (/proc/net/tcp, state 01)."""
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        local, remote, state = line.split()[1:4]
        if state == "01" and int(remote.split(":")[1], 16) == port:
            return True
    return False


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_monitor_listens_beside_a_capture_over_socketcand(tmp_path, capsys):
    with SimAmpProcess("socketcand", rate_hz=1000.0, time_mode="lockstep") as amp:
        port = amp.endpoint.rsplit(":", 1)[1]
        link = tmp_path / "socketcand.toml"
        text = (ROOT / "hil" / "configs" / "links" / "socketcand.toml").read_text()
        link.write_text(text.replace("port = 29536", f"port = {port}"))
        mon = subprocess.Popen([sys.executable, "-m", "tools.main", "monitor", "--link",
                                str(link), "--json", "--duration-s", "60"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               cwd=ROOT,
                               # a background job inherits SIGINT ignored: restore it
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        try:
            # the monitor is connected before the capture starts: an established TCP
            # connection to the daemon's port is the monitor's (nothing else is there yet)
            deadline = time.monotonic() + 60
            while not _connected(int(port)):
                assert mon.poll() is None, mon.stderr.read()
                assert time.monotonic() < deadline, "the monitor never connected"
                time.sleep(0.05)
            assert main(["capture", "position", "--sample", "sponges", "--link",
                         "socketcand", "--can-option", f"port={port}", "--scheduler",
                         str(SCHED), "--watchdog-ms", "500", "--duration-s", "0.5",
                         "-o", str(tmp_path / "a.mcap")]) == 0
            assert "stop: completed" in capsys.readouterr().out
        finally:
            mon.send_signal(signal.SIGINT)  # the monitor prints what it saw and exits
            out, err = mon.communicate(timeout=30)
    seen = json.loads(out)
    rows = {r["message"]: r["count"] for r in seen["rows"]}
    # both directions of the 0.5 s run at 1 kHz: the host's commands, the amplifier's
    # telemetry (plus the connect's identity exchange)
    assert rows.get("COMMAND", 0) >= 500 and rows.get("TELEMETRY", 0) >= 500, rows
    assert rows.get("IDENTITY_REQUEST", 0) >= 1 and rows.get("IDENTITY", 0) >= 1, rows
