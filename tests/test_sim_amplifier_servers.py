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


def slcan_cmd(server: SlcanServer, host: int, text: bytes, *, replies: int | None = None,
              n_frames: int = 0, until=None, timeout_s: float = 5.0) -> tuple[bytes, list]:
    """Write ``text`` and serve until ``replies`` answers (each ends in CR or BEL; default
    one per command line), ``n_frames`` frames and ``until()`` have all come, polling to a
    deadline (a stall delays the answer, it does not fail the test). Expecting nothing,
    serve 50 ms and return what came: the negative checks."""
    os.write(host, text)
    want = text.count(b"\r") if replies is None else replies
    expect_nothing = want == 0 and n_frames == 0 and until is None
    deadline = time.monotonic() + (0.05 if expect_nothing else timeout_s)
    reply, frames = b"", []
    while time.monotonic() < deadline:
        frames += server.read_frames()
        if select.select([host], [], [], 0.002)[0]:
            reply += os.read(host, 4096)
        done = (reply.count(b"\r") + reply.count(b"\a") >= want and len(frames) >= n_frames
                and (until is None or until()))
        if done and not expect_nothing:
            break
    return reply, frames


def test_slcan_commands_python_can_sends_get_adapter_replies(slcan):
    server, host = slcan
    # exactly what python-can's slcanBus.__init__ sends with bitrate=1000000
    reply, _ = slcan_cmd(server, host, b"C\rS8\r\rO\rO\r")
    assert reply == b"\r\r\r\r\a"   # a real adapter refuses the second O (already open)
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
    reply, frames = slcan_cmd(server, host, line, replies=0, n_frames=1)
    assert reply == b"" and frames == [(MessageType.COMMAND, payload)]
    server.write_frame(MessageType.TELEMETRY, bytes.fromhex("0102030405060708"))
    assert read_until(host, b"\r") == b"t%03X80102030405060708\r" % can_id(MessageType.TELEMETRY, 1)
    # frames for another node are not ours
    other = b"t%03X8%s\r" % (can_id(MessageType.COMMAND, 2), payload.hex().encode())
    assert slcan_cmd(server, host, other, replies=0)[1] == []


def test_slcan_closed_channel_and_bitrate_mismatch(slcan):
    server, host = slcan
    line = b"t%03X8%s\r" % (can_id(MessageType.COMMAND, 1), encode_command(1, 0.0).hex().encode())
    reply, frames = slcan_cmd(server, host, line)
    assert reply == b"\a" and frames == []  # channel not open
    slcan_cmd(server, host, b"S6\rO\r")  # 500 kbit/s on a 1 Mbit/s bus
    reply, frames = slcan_cmd(server, host, line, replies=0, until=lambda: server.bus_errors >= 1)
    assert frames == [] and server.bus_errors == 1
    assert slcan_cmd(server, host, b"F\r")[0] == b"F80\r"  # bit 7: bus error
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
            pass  # a wrong bus name: see test_socketcand_conformance.py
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
        got: list = []
        deadline = time.monotonic() + 5.0  # poll: the pty may be slow on a loaded machine
        while (not got or server.rejected < 1 or server.foreign < 1) and time.monotonic() < deadline:
            got += server.read_frames()
            time.sleep(0.001)
        assert got == [(MessageType.COMMAND, payload)]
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


# (host sends, adapter answers) from closed, byte for byte, as a Lawicel/CANable adapter
LAWICEL_TABLE = [
    (b"F\r", b"\a"),            # status flags only while open
    (b"Z1\r", b"\r"),           # timestamps on: only while closed
    (b"S8\r", b"\r"),
    (b"O\r", b"\r"),
    (b"O\r", b"\a"),            # already open
    (b"L\r", b"\a"),
    (b"Z0\r", b"\a"),           # not while open
    (b"S6\r", b"\a"),           # no bitrate change while open
    (b"F\r", b"F00\r"),
    (b"V\r", b"V1013\r"),
    (b"N\r", b"NSIM1\r"),
    (b"r1238\r", b""),          # a valid RTR frame: sent, no reply (as t)
    (b"R123456788\r", b""),
    (b"t12"+b"3\r", b"\a"),     # malformed: no DLC
    (b"t8001AA\r", b"\a"),      # 11-bit id out of range
    (b"C\r", b"\r"),
    (b"t1231AA\r", b"\a"),      # closed: nothing is transmitted
    (b"L\r", b"\r"),            # listen only
    (b"t1231AA\r", b"\a"),      # ... transmits nothing
    (b"C\r", b"\r"),
]


def _slcan_exchange(srv, fd, send: bytes) -> bytes:
    import os
    import select as _select
    import time as _time

    os.write(fd, send)
    got = b""
    deadline = _time.monotonic() + 0.3
    while _time.monotonic() < deadline:
        srv.read_frames()
        if _select.select([fd], [], [], 0.01)[0]:
            got += os.read(fd, 256)
            if got.endswith((b"\r", b"\a")):
                break
    return got


def test_slcan_server_answers_the_lawicel_table_byte_for_byte():
    import os
    import termios

    from hil.sim.slcan_server import SlcanServer

    srv = SlcanServer(1)
    fd = os.open(srv.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        attrs = termios.tcgetattr(fd)
        attrs[3] &= ~(termios.ICANON | termios.ECHO)
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
        answers = [(send, _slcan_exchange(srv, fd, send)) for send, _ in LAWICEL_TABLE]
        assert answers == LAWICEL_TABLE
    finally:
        os.close(fd)
        srv.close()


def test_slcan_server_extended_frame_is_not_our_11_bit_one_and_z1_stamps():
    import os
    import time as _time

    from hil.sim.slcan_server import SlcanServer

    srv = SlcanServer(1)
    fd = os.open(srv.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        ident = can_id(MessageType.IDENTITY_REQUEST, 1)
        os.write(fd, b"Z1\rS8\rO\r" + b"T%08X0\r" % ident + b"t%03X0\r" % ident)
        frames = []
        deadline = _time.monotonic() + 1
        while not frames and _time.monotonic() < deadline:
            frames += srv.read_frames()
            _time.sleep(0.005)
        assert frames == [(MessageType.IDENTITY_REQUEST, b"")]   # the 29-bit one is dropped
        os.read(fd, 256)
        srv.write_frame(MessageType.TELEMETRY, bytes(8))
        _time.sleep(0.05)
        line = os.read(fd, 256)
        tel = can_id(MessageType.TELEMETRY, 1)
        assert line.startswith(b"t%03X8%s" % (tel, b"00" * 8)) and line.endswith(b"\r")
        assert len(line) == len(b"t%03X8" % tel) + 16 + 4 + 1   # Z1: 4 hex digits of ms
        assert int(line[-5:-1], 16) < 60000
    finally:
        os.close(fd)
        srv.close()
