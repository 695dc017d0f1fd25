"""The same commands over a link: BenchRun + the simulated amplifier on python-can's
virtual bus (configs/links/virtual.toml), the recorder in its own process."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
import warnings
from pathlib import Path

import can
import numpy as np
import pytest
from _recording_helpers import sigkill_once_recorded

from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import MessageType
from hil.recording import read_recording
from hil.recording.analysis import rmse_summary
from tools.main import main

ROOT = Path(__file__).resolve().parent.parent
# Tests on a shared 2-core VM: ride through stalls (an overrun stop is a timing result,
# measured by bench/ scripts, not something a unit test may fail on) and take no SCHED_FIFO.
SCHED = ROOT / "tests" / "data" / "scheduler-lenient.toml"
# The amplifier's command watchdog is wall-clock: 0.5 s rides through a loaded CI machine.
LINK = ["--link", "virtual", "--rate-hz", "1000", "--scheduler", str(SCHED),
        "--watchdog-ms", "500"]


def hil(*argv) -> int:
    return main([str(a) for a in argv])


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_capture_replay_report_over_the_virtual_link(tmp_path, capsys):
    d = tmp_path
    assert hil("capture", "position", "--sample", "balloons", *LINK, "--duration-s", 2,
               "-o", d / "a.mcap", "--bus-log", d / "a.blf") == 0
    assert hil("capture", "position", "--sample", "sponges", *LINK, "--duration-s", 2,
               "--seed", 2, "-o", d / "b.mcap") == 0
    # soft samples and 2 s: torques stay well inside the amplifier and supervisor limits
    assert hil("replay", d / "a.mcap", d / "b.mcap", "--sample", "puffs", "--link", "virtual",
               "--scheduler", SCHED, "--watchdog-ms", 500, "-o", d / "ad.mcap") == 0
    capsys.readouterr()
    for name in ("a", "b", "ad"):
        rec = read_recording(d / f"{name}.mcap")
        assert rec.stop_reason == "completed" and rec.n_samples == 2000
        assert rec.metadata["link"].startswith("virtual") and rec.metadata["simulated"] is True
        # the runtime's figure (summed tick by tick in the loop) and the file's samples
        runtime = rec.summary["rmse_position_rad"]
        from_file = rmse_summary(rec.samples, "position")["rmse_measured"]
        assert math.isclose(runtime, from_file, rel_tol=1e-12), (runtime, from_file)
        for ch in ("lateness_us", "tau_sent_nm", "seq", "encoder_count", "ref_position_rad"):
            assert ch in rec.samples.dtype.names
        assert np.array_equal(rec.channel("tick"), np.arange(2000))
    ad = read_recording(d / "ad.mcap")
    assert ad.metadata["mode"] == "adaptive" and 0.1 < np.mean(ad.channel("alpha_a")) < 0.95
    assert hil("report", d / "ad.mcap", "--no-figures") == 0
    assert "(identical)" in capsys.readouterr().out
    # the raw bus log: every command and telemetry frame of the run, readable by python-can
    frames = list(can.LogReader(d / "a.blf"))
    cmd_id = can_id(MessageType.COMMAND, 1)
    tel_id = can_id(MessageType.TELEMETRY, 1)
    tx_cmd = [f for f in frames if f.arbitration_id == cmd_id and not f.is_rx]
    rx_tel = [f for f in frames if f.arbitration_id == tel_id and f.is_rx]
    assert len(tx_cmd) >= 2000 and len(rx_tel) >= 2000


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_zero_over_the_virtual_link(capsys):
    assert hil("zero", "--sample", "sponges", *LINK, "--gap-rad", 0.1) == 0
    out = capsys.readouterr().out
    x = float(out.split("contact at ")[1].split()[0])
    assert 0.095 < x < 0.15, out


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_sigkill_of_the_control_process_over_a_link(tmp_path):
    """The recorder process outlives the killed loop, drains the ring and closes the file."""
    out = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "tools.main", "capture", "position", "--sample", "balloons",
         *LINK, "--duration-s", "20", "-o", str(out)],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        killed_at_ns = sigkill_once_recorded(proc, out, 1500, timeout_s=120, then_s=0.3)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # the recorder notices within its poll period and closes the file
    for _ in range(100):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rec = read_recording(out)
        if not rec.truncated:
            break
        time.sleep(0.1)
    assert rec.stop_reason == "control process died"
    computed_s = (killed_at_ns - rec.metadata["created_unix_ns"]) / 1e9
    recovered_s = rec.n_samples / 1000.0
    # the writer opened before the loop started, so the loop ran at most computed_s
    print(f"recovered {recovered_s:.3f} s, computed at most {computed_s:.3f} s")
    assert recovered_s >= computed_s - 0.5, (recovered_s, computed_s)
    assert np.array_equal(rec.channel("tick"), np.arange(rec.n_samples))
