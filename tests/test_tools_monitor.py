"""``hil monitor``: the model against frames of the protocol, and the live screen under
tmux against ``hil sim-amp`` in its own process (keys sent, the pane read)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import tomli_w

from firmware_protocol import messages
from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import DeviceState, FaultCode, MessageType, StatusBits
from hil.jobs.monitor import BusMonitor
from hil.runtime.simamp import SimAmpProcess

ROOT = Path(__file__).resolve().parent.parent


def hb(state, fault, status, uptime_ms):
    return messages.encode(MessageType.HEARTBEAT, state=state, fault_code=fault, status=status,
                           rx_error_count=0, uptime_ms=uptime_ms)


def test_monitor_model_decodes_counts_rates_and_node_state():
    m = BusMonitor()
    hb_id = can_id(MessageType.HEARTBEAT, 1)
    for i in range(21):  # 10 Hz for 2 s
        m.feed(hb_id, hb(DeviceState.DISABLED, FaultCode.NONE, 0, 100 * i), 0.1 * i)
    snap = m.snapshot(2.0)
    (row,) = snap["rows"]
    assert row["message"] == "HEARTBEAT" and row["node"] == 1 and row["count"] == 21
    assert row["rate_hz"] == pytest.approx(10.0, abs=0.6)  # 20 frames after the first in 2 s
    assert "state=DISABLED fault_code=NONE" in row["fields"]
    m.feed(can_id(MessageType.FAULT_REPORT, 1), messages.encode(
        MessageType.FAULT_REPORT, fault_code=FaultCode.WATCHDOG_TIMEOUT,
        state=DeviceState.FAULT, device_time_us=5, detail=5100), 2.05)
    m.feed(hb_id, hb(DeviceState.FAULT, FaultCode.WATCHDOG_TIMEOUT, StatusBits.FAULT, 2100), 2.1)
    (node,) = m.snapshot(2.1)["nodes"]
    assert node["state"] == "FAULT" and node["fault"] == "WATCHDOG_TIMEOUT"
    assert node["status"] == ["FAULT"] and node["last_fault_report"] == "WATCHDOG_TIMEOUT " \
        "(detail 5100)"
    # not ours: an unknown function code, an extended id, an RTR frame; counted and kept
    m.feed(0x7E1, b"\x01\x02", 2.2)
    m.feed(hb_id, b"\x00" * 8, 2.3, is_extended_id=True)
    m.feed(hb_id, b"", 2.4, is_remote=True)
    snap = m.snapshot(2.4)
    assert snap["foreign"][0x7E1] == {"count": 1, "data": "0102"}
    assert sum(snap["rejected"].values()) == 3 and snap["rejected"]["remote"] == 1
    assert snap["frames"] == 26


def _link(amp, path: Path) -> Path:
    path.write_text(tomli_w.dumps(amp.link.model_dump(exclude_none=True)), encoding="utf-8")
    return path


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_monitor_json_for_scripts(tmp_path):
    with SimAmpProcess("slcan", rate_hz=1000.0, time_mode="realtime") as amp:
        out = subprocess.run(
            [sys.executable, "-m", "tools.main", "monitor", "--link", _link(amp, tmp_path / "l.toml"),
             "--identify", "--duration-s", "2.5", "--json"],
            cwd=ROOT, capture_output=True, text=True, timeout=90)
    assert out.returncode == 0, out.stderr
    snap = json.loads(out.stdout)
    rows = {r["message"]: r for r in snap["rows"]}
    assert rows["IDENTITY"]["count"] == 1
    # heartbeat_period_ms = 100: 10 Hz (the rate over the last full second)
    assert 20 <= rows["HEARTBEAT"]["count"] <= 30 and 7 <= rows["HEARTBEAT"]["rate_hz"] <= 13
    assert snap["nodes"][0]["identity"].startswith("vendor 0x4d54 product 0x4018")


class Tmux:
    """A tmux server of our own (its own socket), one session."""

    def __init__(self, name: str):
        self.sock = f"hil-test-{os.getpid()}-{name}"

    def __call__(self, *args: str) -> str:
        return subprocess.run(["tmux", "-L", self.sock, *args], capture_output=True,
                              text=True, timeout=30, check=True).stdout

    def pane(self) -> str:
        return self("capture-pane", "-p", "-t", "mon")

    def wait_for(self, pattern: str, timeout_s: float = 60.0) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            text = self.pane()
            if re.search(pattern, text, re.M):
                return text
            if time.monotonic() > deadline:
                raise AssertionError(f"{pattern!r} not on the screen within {timeout_s} s:\n{text}")
            time.sleep(0.2)

    def close(self) -> None:
        subprocess.run(["tmux", "-L", self.sock, "kill-server"], capture_output=True, timeout=30)


@pytest.mark.slow
@pytest.mark.timeout(240)
@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed (apt-get "
                    "install tmux): the live screen is tested in a real terminal")
def test_monitor_screen_under_tmux(tmp_path):
    # the amplifier overheats 20 s after it starts (injected, device clock): the screen
    # shows it DISABLED first (a loaded machine may take seconds to start the monitor)
    with SimAmpProcess("socketcand", rate_hz=1000.0, time_mode="realtime",
                       inject="fault_after_s=20,fault_code=6") as amp:
        link = _link(amp, tmp_path / "l.toml")
        tmux = Tmux("mon")
        cmd = (f"cd {ROOT} && {sys.executable} -m tools.main monitor --link {link} --identify; "
               "echo EXIT=$?; sleep 60")
        try:
            tmux("new-session", "-d", "-s", "mon", "-x", "160", "-y", "30", cmd)
            screen = tmux.wait_for(r"node 1: state DISABLED, fault NONE")
            assert re.search(r"hil monitor on CAN socketcand can0@127\.0\.0\.1:\d+", screen)
            assert "vendor 0x4d54 product 0x4018 firmware 1.0 protocol 1.0" in screen
            assert re.search(r"0x141\s+IDENTITY\s+1\s+1\s", screen), screen
            first = int(re.search(r"0x0A1\s+HEARTBEAT\s+1\s+(\d+)", screen)[1])
            screen = tmux.wait_for(r"node 1: state FAULT, fault OVERTEMPERATURE", 60)
            assert "last FAULT_REPORT: OVERTEMPERATURE (detail 0)" in screen
            m = re.search(r"0x0A1\s+HEARTBEAT\s+1\s+(\d+)\s+([\d.]+)\s+state=FAULT", screen)
            assert m and int(m[1]) > first, screen
            assert 5 <= float(m[2]) <= 15, screen  # 10 Hz heartbeat, in and after FAULT
            tmux("send-keys", "-t", "mon", "q")
            tmux.wait_for(r"^EXIT=0$", 30)
        finally:
            tmux.close()


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_monitor_live_view(tmp_path):
    from _foxglove_client import collect
    from test_live_view import free_port

    port = free_port()
    with SimAmpProcess("slcan", rate_hz=1000.0, time_mode="realtime") as amp:
        proc = subprocess.Popen(
            [sys.executable, "-m", "tools.main", "monitor", "--link",
             _link(amp, tmp_path / "l.toml"), "--identify", "--duration-s", "4", "--json",
             "--live",
             "--live-port", str(port)], cwd=ROOT, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)
        try:
            got = collect(f"ws://127.0.0.1:{port}", connect_timeout_s=60, timeout_s=60)
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    assert proc.returncode == 0, err
    assert {"/hil/can/HEARTBEAT", "/hil/can/TELEMETRY", "/hil/monitor"} <= set(got.channels)
    hbs = got.json("/hil/can/HEARTBEAT")
    assert hbs and all(h["node"] == 1 and h["state"] == int(DeviceState.DISABLED) for h in hbs)
    # the heartbeat every 100 ms, the node table at the 4 Hz refresh
    assert 7 <= got.wall_rate_hz("/hil/can/HEARTBEAT") <= 13
    assert 2.5 <= got.wall_rate_hz("/hil/monitor") <= 5.5
    assert got.json("/hil/monitor")[-1]["nodes"][0]["state"] == "DISABLED"
    assert json.loads(out)["rows"][0]["message"] == "HEARTBEAT"
