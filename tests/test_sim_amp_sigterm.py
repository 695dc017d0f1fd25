"""`hil sim-amp` exits within 0.5 s of SIGTERM, also while nobody reads what it sends."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import MessageType


@pytest.mark.slow
@pytest.mark.timeout(120)
@pytest.mark.parametrize("serve", ["slcan", "serial", "socketcand"])
def test_sigterm_stops_within_half_a_second(serve):
    proc = subprocess.Popen([sys.executable, "-m", "hil.sim.serve", "--serve", serve],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    keep = None
    try:
        addr = proc.stdout.readline().strip()
        assert addr, proc.stderr.read()
        # the host speaks once (heartbeats start at 10 Hz), then stops reading
        if serve == "slcan":
            keep = os.open(addr, os.O_RDWR | os.O_NOCTTY)
            os.write(keep, f"S8\rO\rt{can_id(MessageType.IDENTITY_REQUEST, 1):03X}0\r".encode())
        elif serve == "socketcand":
            host, port = addr.rsplit(":", 1)
            keep = socket.create_connection((host, int(port)))
            keep.sendall(b"< open can0 >< rawmode >")
        time.sleep(2.0)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=30)
        took_s = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if isinstance(keep, int):
            os.close(keep)
        elif keep is not None:
            keep.close()
    # measured 0.02-0.03 s (it used to take 1.3-1.8 s in interpreter teardown)
    assert rc == 0 and took_s < 0.5, took_s
    assert "torque free: True" in proc.stderr.read()
