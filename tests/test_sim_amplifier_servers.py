"""The simulated amplifier's link servers, byte for byte: SLCAN on a pty, socketcand on
TCP, the serial framing on a pty. The test plays the host with raw reads and writes."""

from __future__ import annotations

import os
import select
import socket
import time

import pytest

from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import MessageType
from firmware_protocol.fastcodec import decode_telemetry, encode_command
from firmware_protocol.serial_framing import Deframer, frame
from hil.sim.serial_server import SerialServer
from hil.sim.slcan_server import SlcanServer
from hil.sim.socketcand_server import SocketcandServer

pytestmark = pytest.mark.timeout(20)


def read_until(fd: int, end: bytes, timeout_s: float = 2.0) -> bytes:
    buf = b""
    deadline = time.monotonic() + timeout_s
    while not buf.endswith(end):
        r, _, _ = select.select([fd], [], [], max(deadline - time.monotonic(), 0))
        if not r:
            raise AssertionError(f"timeout, got {buf!r}")
        buf += os.read(fd, 4096)
    return buf


@pytest.fixture
def slcan():
    server = SlcanServer(node_id=1, bus_bitrate=1_000_000)
    host = os.open(server.path, os.O_RDWR | os.O_NOCTTY)
    yield server, host
    os.close(host)
    server.close()


def slcan_cmd(server: SlcanServer, host: int, text: bytes) -> tuple[bytes, list]:
    os.write(host, text)
    time.sleep(0.01)
    frames = server.read_frames()
    r, _, _ = select.select([host], [], [], 0.2)
    return (os.read(host, 4096) if r else b""), frames


def test_slcan_commands_python_can_sends_get_adapter_replies(slcan):
    server, host = slcan
    # exactly what python-can's slcanBus.__init__ sends with bitrate=1000000
    reply, _ = slcan_cmd(server, host, b"C\rS8\r\rO\rO\r")
    assert reply == b"\r\r\r\r\r"
    assert server.is_open and server.host_bitrate == 1_000_000
    assert slcan_cmd(server, host, b"V\r")[0] == b"V1013\r"
    assert slcan_cmd(server, host, b"N\r")[0] == b"NSIM1\r"
    assert slcan_cmd(server, host, b"F\r")[0] == b"F00\r"
    assert slcan_cmd(server, host, b"S6\r")[0] == b"\a"  # bitrate change while open
    assert slcan_cmd(server, host, b"Q\r")[0] == b"\a"  # unknown command


def test_slcan_frames_both_ways(slcan):
    server, host = slcan
    slcan_cmd(server, host, b"S8\rO\r")
    payload = encode_command(7, 0.25)
    line = b"t%03X8%s\r" % (can_id(MessageType.COMMAND, 1), payload.hex().upper().encode())
    reply, frames = slcan_cmd(server, host, line)
    assert reply == b"" and frames == [(MessageType.COMMAND, payload)]
    server.write_frame(MessageType.TELEMETRY, bytes.fromhex("0102030405060708"))
    assert read_until(host, b"\r") == b"t%03X80102030405060708\r" % can_id(MessageType.TELEMETRY, 1)
    # frames for another node are not ours
    other = b"t%03X8%s\r" % (can_id(MessageType.COMMAND, 2), payload.hex().encode())
    assert slcan_cmd(server, host, other)[1] == []


def test_slcan_closed_channel_and_bitrate_mismatch(slcan):
    server, host = slcan
    line = b"t%03X8%s\r" % (can_id(MessageType.COMMAND, 1), encode_command(1, 0.0).hex().encode())
    reply, frames = slcan_cmd(server, host, line)
    assert reply == b"\a" and frames == []  # channel not open
    slcan_cmd(server, host, b"S6\rO\r")  # 500 kbit/s on a 1 Mbit/s bus
    reply, frames = slcan_cmd(server, host, line)
    assert frames == [] and server.bus_errors == 1
    assert slcan_cmd(server, host, b"F\r")[0] == b"F08\r"  # bus error flag
    server.write_frame(MessageType.TELEMETRY, bytes(8))
    assert select.select([host], [], [], 0.05)[0] == []  # nothing gets through either way


def test_socketcand_handshake_and_frames():
    server = SocketcandServer(node_id=1, port=0, channel="can0")
    frames: list = []

    def reply(s: socket.socket, text: bytes | None = None) -> bytes:
        """Send ``text``, serve until the server answers; the answer (one segment)."""
        if text is not None:
            s.sendall(text)
        deadline = time.monotonic() + 2
        while time.monotonic() < deadline:
            frames.extend(server.read_frames())
            if select.select([s], [], [], 0.002)[0]:
                return s.recv(256)
        raise AssertionError("no answer")

    try:
        with socket.create_connection((server.host, server.port), timeout=2) as s:
            assert reply(s) == b"< hi >"
            assert reply(s, b"< open vcan9 >") == b"< error unknown bus >"
            assert reply(s, b"< open can0 >") == b"< ok >"
            assert reply(s, b"< rawmode >") == b"< ok >"
            payload = encode_command(3, -0.125)
            ident = can_id(MessageType.COMMAND, 1)
            # python-can's client: unpadded hex bytes; two frames in one segment
            one = f"< send {ident:03X} 8 " + " ".join(f"{b:x}" for b in payload) + " >"
            s.sendall((one + one).encode())
            deadline = time.monotonic() + 2
            while len(frames) < 2 and time.monotonic() < deadline:
                frames.extend(server.read_frames())
                time.sleep(0.001)
            assert frames == [(MessageType.COMMAND, payload)] * 2
            server.write_frame(MessageType.TELEMETRY, bytes.fromhex("00ff00ff00ff00ff"))
            text = s.recv(256).decode()
            tel_id = can_id(MessageType.TELEMETRY, 1)
            assert text.startswith(f"< frame {tel_id:03X} ") and text.endswith(" 00FF00FF00FF00FF >")
        # client gone: the server waits for the next one
        deadline = time.monotonic() + 2
        while server.client is not None and time.monotonic() < deadline:
            server.read_frames()
            time.sleep(0.002)
        assert server.client is None and server.mode == "closed"
    finally:
        server.close()


def test_serial_server_frames_and_rejects_bad_crc():
    server = SerialServer(node_id=1)
    host = os.open(server.path, os.O_RDWR | os.O_NOCTTY)
    try:
        payload = encode_command(9, 0.5)
        data = frame(MessageType.COMMAND, 1, payload)
        bad = bytearray(data)
        bad[3] ^= 0x01
        os.write(host, bytes(bad) + data + frame(MessageType.COMMAND, 2, payload))
        time.sleep(0.02)
        assert server.read_frames() == [(MessageType.COMMAND, payload)]
        assert server.rejected == 1 and server.foreign == 1
        tel = bytes.fromhex("1000200030004000")
        server.write_frame(MessageType.TELEMETRY, tel)
        server.write_corrupt(MessageType.TELEMETRY, tel)
        raw = read_until(host, b"\x00")
        while raw.count(b"\x00") < 2:
            raw += read_until(host, b"\x00")
        d = Deframer()
        assert d.feed(raw) == [(MessageType.TELEMETRY, 1, tel)]
        assert sum(d.rejected.values()) == 1  # the corrupted copy
        decode_telemetry(tel)
    finally:
        os.close(host)
        server.close()


def test_slcan_over_tcp_second_client_is_turned_away():
    """A second local client must not take over the SLCAN-over-TCP link (issue 11)."""
    import socket as _socket
    import time as _time

    from hil.sim.slcan_server import SlcanServer

    srv = SlcanServer(1, tcp=True)
    host, port = srv.pty.host, srv.pty.port
    first = _socket.create_connection((host, port), timeout=2)
    try:
        def pump_until(cond, what):
            deadline = _time.monotonic() + 5
            while _time.monotonic() < deadline:
                srv.read_frames()
                if cond():
                    return
                _time.sleep(0.005)
            raise AssertionError(what)

        pump_until(lambda: srv.pty.client is not None, "first client not accepted")
        second = _socket.create_connection((host, port), timeout=2)
        pump_until(lambda: srv.pty.refused == 1, "second client not refused")
        assert second.recv(16) == b""     # closed at once, never served
        second.close()
        first.sendall(b"V\r")
        got = b""
        deadline = _time.monotonic() + 5
        while not got.endswith(b"\r") and _time.monotonic() < deadline:
            srv.read_frames()
            first.settimeout(0.01)
            try:
                got += first.recv(64)
            except TimeoutError:
                pass
        assert got == b"V1013\r"          # the first client still owns the link
    finally:
        first.close()
        srv.close()
