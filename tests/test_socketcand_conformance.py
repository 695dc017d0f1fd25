"""The simulated socketcand daemon against socketcand's protocol document
(linux-can/socketcand doc/protocol.md), byte for byte, with a raw socket client and with
python-can's own socketcand client, several clients at once; all on 127.0.0.1.

Where the document is silent the expected bytes are those of the daemon's sources
(state_nobus.c, state_bcm.c, state_raw.c): no reply to a frame command, success or
malformed; ``< error unknown command >`` for a command wrong in its mode or a switch to
the mode already in force."""

from __future__ import annotations

import errno
import select
import socket
import threading
import time

import can
import pytest
from _socketcand_pump import SocketcandPump

from firmware_protocol.can_ids import can_id
from firmware_protocol.enums import MessageType
from hil.sim.socketcand_server import SocketcandServer

pytestmark = pytest.mark.timeout(60)

UNKNOWN = b"< error unknown command >"
CMD = can_id(MessageType.COMMAND, 1)          # 0x061: a frame the amplifier takes
TEL = can_id(MessageType.TELEMETRY, 1)        # 0x081: a frame the amplifier sends
IDENT = can_id(MessageType.IDENTITY, 1)
STATE = can_id(MessageType.STATE_CONTROL, 1)  # 0x021: ENABLE / DISABLE
QUIET_S = 0.15  # how long a "no reply" row waits (the server answers within ~1 ms idle)


def _collect(server: SocketcandServer, sock: socket.socket, wait_s: float,
             frames: list, until: bytes | None = None) -> bytes:
    """Serve and read for up to ``wait_s`` (or until the reply ends with ``until``)."""
    got = b""
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        frames.extend(server.read_frames())
        if select.select([sock], [], [], 0.002)[0]:
            chunk = sock.recv(4096)
            if not chunk:
                return got + b"<closed>"
            got += chunk
            if until is not None and got.endswith(until):
                break
    return got


def _exchange(server, sock, send: bytes, want: bytes, frames: list) -> bytes:
    sock.sendall(send)
    if want:
        return _collect(server, sock, 3.0, frames, until=want[-1:])
    return _collect(server, sock, QUIET_S, frames)


# (client sends, server answers) from a fresh connection after '< hi >', byte for byte
TABLE = [
    (b"< rawmode >", UNKNOWN),                       # NO_BUS: only open (and bit timing)
    (b"< open can0 >", b"< ok >"),                   # -> BCM mode (the default)
    (b"< bcmmode >", UNKNOWN),                       # already BCM: no state change
    (b"< echo >", b"< echo >"),
    (b"< frobnicate 1 >", UNKNOWN),
    (b"< send 123 0 >", b""),                        # the document's examples: no reply
    (b"< send 1AAAAAAA 2 1 F1 >", b""),
    (b"< send %03X 2 1 F1 >" % CMD, b""),            # reaches the amplifier
    (b"< send %08X 2 1 F1 >" % CMD, b""),            # 29-bit: not the amplifier's frame
    (b"< send 123 9 1 2 3 4 5 6 7 8 9 >", b""),      # malformed (DLC 9): dropped, no reply
    (b"< send 123 2 1 >", b""),                      # fewer bytes than the DLC: dropped
    (b"< sendrtr 123 0 >", b""),
    (b"< add 1 0 123 8 11 22 33 44 55 66 77 88 >", b""),
    (b"< update 123 3 11 22 33 >", b""),
    (b"< delete 123 >", b""),
    (b"< filter 0 0 123 1 FF >", b""),
    (b"< filter 1 500000 123 8 FF 00 F8 00 00 00 00 00 >", b""),
    (b"< subscribe 0 0 123 >", b""),
    (b"< unsubscribe 123 >", b""),
    (b"< muxfilter 0 0 123 2 FF 00 00 00 00 00 00 00 33 FF FF FF FF FF FF FF >", UNKNOWN),
    (b"< controlmode >", UNKNOWN),                   # not served by the simulation
    (b"< rawmode >", b"< ok >"),
    (b"< rawmode >", UNKNOWN),
    (b"< subscribe 0 0 123 >", UNKNOWN),             # RAW: no reception commands
    (b"< add 1 0 123 0 >", UNKNOWN),
    (b"< echo >", b"< echo >"),
    (b"< send %03X 1 FF >" % CMD, b""),              # "the send command works as in BCM"
    (b"< bcmmode >", b"< ok >"),
]


def test_command_table_byte_for_byte_with_a_raw_socket():
    server = SocketcandServer(node_id=1, port=0, channel="can0")
    frames: list = []
    try:
        with socket.create_connection((server.host, server.port), timeout=3) as s:
            assert _collect(server, s, 3.0, frames, until=b">") == b"< hi >"
            answers = [(send, _exchange(server, s, send, want, frames)) for send, want in TABLE]
            assert answers == TABLE
        # of all those sends, the amplifier got its own 11-bit frames and nothing else
        assert frames == [(MessageType.COMMAND, b"\x01\xf1"), (MessageType.COMMAND, b"\xff")]
    finally:
        server.close()


def test_wrong_bus_name_is_an_error_and_the_connection_closes():
    server = SocketcandServer(node_id=1, port=0, channel="can0")
    frames: list = []
    try:
        with socket.create_connection((server.host, server.port), timeout=3) as s:
            assert _collect(server, s, 3.0, frames, until=b">") == b"< hi >"
            s.sendall(b"< open vcan9 >")
            assert _collect(server, s, 3.0, frames) == b"< error could not open bus ><closed>"
        assert server.sessions == []
        with pytest.raises(can.CanError, match="could not open bus"):
            _pumped(server, lambda: can.Bus(interface="socketcand", host=server.host,
                                            port=server.port, channel="vcan9"))
    finally:
        server.close()


def _pumped(server, fn):
    """Run ``fn`` (a blocking python-can call) while this thread serves."""
    box: dict = {}

    def call():
        try:
            box["v"] = fn()
        except BaseException as exc:
            box["e"] = exc

    t = threading.Thread(target=call)
    t.start()
    while t.is_alive():
        server.read_frames()
        server.wait(0.002)
    t.join()
    if "e" in box:
        raise box["e"]
    return box["v"]


def _poll(server, sock, frames, cond, what, wait_s=3.0) -> bytes:
    got = b""
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        got += _collect(server, sock, 0.01, frames)
        if cond(got):
            return got
    raise AssertionError(f"{what}: got {got!r}")


def _bcm_client(server, frames) -> socket.socket:
    s = socket.create_connection((server.host, server.port), timeout=3)
    assert _collect(server, s, 3.0, frames, until=b">") == b"< hi >"
    assert _exchange(server, s, b"< open can0 >", b"< ok >", frames) == b"< ok >"
    return s


def test_bcm_subscribe_filter_and_throttle_frames_byte_for_byte():
    server = SocketcandServer(node_id=1, port=0, channel="can0")
    frames: list = []
    try:
        with _bcm_client(server, frames) as s:
            server.write_frame(MessageType.TELEMETRY, bytes(8))
            assert _collect(server, s, QUIET_S, frames) == b""   # nothing subscribed yet
            assert _exchange(server, s, b"< subscribe 0 0 %03X >" % TEL, b"", frames) == b""
            server.write_frame(MessageType.TELEMETRY, bytes.fromhex("00ff00ff00ff00ff"))
            server.write_frame(MessageType.IDENTITY, bytes(8))    # not subscribed
            got = _poll(server, s, frames, lambda g: g.endswith(b">"), "subscribed frame")
            ts, tail = got.split()[3], got.split()[4:]
            assert got.startswith(b"< frame %03X " % TEL)
            assert abs(float(ts) - time.time()) < 5.0            # epoch seconds.microseconds
            assert len(ts.split(b".")[1]) == 6
            # BCM mode spaces the bytes, as the document's frame example
            assert b" ".join(tail) == b"00 FF 00 FF 00 FF 00 FF >"
            assert got.endswith(b" 00 FF 00 FF 00 FF 00 FF >") and got.count(b"<") == 1
            assert _exchange(server, s, b"< unsubscribe %03X >" % TEL, b"", frames) == b""
            server.write_frame(MessageType.TELEMETRY, bytes(8))
            assert _collect(server, s, QUIET_S, frames) == b""

            # content filter on byte 0 (mask FF): only a change under the mask is sent
            assert _exchange(server, s, b"< filter 0 0 %03X 1 FF >" % TEL, b"", frames) == b""
            for data in ("0100000000000000", "0100000000000099", "0200000000000099"):
                server.write_frame(MessageType.TELEMETRY, bytes.fromhex(data))
            got = _poll(server, s, frames, lambda g: g.count(b">") == 2, "filtered frames")
            time.sleep(QUIET_S)
            got += _collect(server, s, QUIET_S, frames)
            lines = [ln.split(b" ", 4)[4] for ln in got.split(b">")[:-1]]
            assert lines == [b"01 00 00 00 00 00 00 00 ", b"02 00 00 00 00 00 00 99 "]

            # throttled subscription: at most one frame per 0.3 s, the latest held back
            assert _exchange(server, s, b"< subscribe 0 300000 %03X >" % TEL, b"", frames) == b""
            t0 = time.perf_counter()
            for i in (1, 2, 3):
                server.write_frame(MessageType.TELEMETRY, bytes([i]) * 8)
            got = _poll(server, s, frames, lambda g: g.count(b">") == 2, "throttled frames")
            assert time.perf_counter() - t0 >= 0.3   # the held one waits out the interval
            lines = [ln.split(b" ", 4)[4] for ln in got.split(b">")[:-1]]
            assert lines == [b"01 01 01 01 01 01 01 01 ", b"03 03 03 03 03 03 03 03 "]
        assert frames == []
    finally:
        server.close()


def test_bcm_cyclic_send_job_add_update_delete_reaches_the_amplifier():
    server = SocketcandServer(node_id=1, port=0, channel="can0")
    frames: list = []
    try:
        with _bcm_client(server, frames) as s:
            t0 = time.perf_counter()
            s.sendall(b"< add 0 20000 %03X 2 AA 01 >" % CMD)
            deadline = time.monotonic() + 5
            while len(frames) < 2 and time.monotonic() < deadline:
                frames += server.read_frames()
                server.wait(0.05)
            first_after_s = time.perf_counter() - t0
            assert frames[:2] == [(MessageType.COMMAND, b"\xaa\x01")] * 2
            assert first_after_s >= 0.02 * 2   # the first frame one interval after add
            s.sendall(b"< update %03X 2 BB 02 >" % CMD)  # new content, same timer
            while (MessageType.COMMAND, b"\xbb\x02") not in frames and time.monotonic() < deadline:
                frames += server.read_frames()
                server.wait(0.05)
            assert (MessageType.COMMAND, b"\xbb\x02") in frames
            s.sendall(b"< delete %03X >" % CMD)
            _collect(server, s, 0.05, frames)    # the delete is read
            n = len(frames)
            assert _collect(server, s, 0.2, frames) == b"" and len(frames) == n  # stopped
            # a single BCM send goes through as well
            assert _exchange(server, s, b"< send %03X 1 7 >" % CMD, b"", frames) == b""
            assert frames[-1] == (MessageType.COMMAND, b"\x07")
            # a job with a zero interval is kept but never sent
            s.sendall(b"< add 0 0 %03X 1 9 >" % CMD)
            assert _collect(server, s, 0.2, frames) == b"" and len(frames) == n + 1
    finally:
        server.close()


def _recv_all(bus: can.BusABC, n: int, wait_s: float = 5.0) -> list[can.Message]:
    out: list[can.Message] = []
    deadline = time.monotonic() + wait_s
    while len(out) < n and time.monotonic() < deadline:
        m = bus.recv(0.05)
        if m is not None:
            out.append(m)
    return out


def test_several_clients_one_controls_the_others_listen():
    server = SocketcandServer(node_id=1, port=0, channel="can0")
    pump = SocketcandPump(server)
    opts = {"interface": "socketcand", "host": server.host, "port": server.port,
            "channel": "can0"}
    try:
        # a raw monitor first: connected first, it still only listens (it sends nothing)
        mon = socket.create_connection((server.host, server.port), timeout=3)
        mon.sendall(b"< open can0 >")
        pump.until(lambda: server.sessions and server.sessions[0].mode == "bcm", "open")
        mon.sendall(b"< rawmode >")
        pump.until(lambda: server.sessions[0].mode == "raw", "rawmode")
        host = can.Bus(**opts)        # python-can's client: the host that controls
        listener = can.Bus(**opts)    # a second python-can client: a listener
        assert mon.recv(64) == b"< hi >< ok >< ok >"
        host.send(can.Message(arbitration_id=CMD, data=b"\x01\x02", is_extended_id=False))
        pump.until(lambda: pump.frames, "the controller's frame reaches the amplifier")
        assert pump.frames == [(MessageType.COMMAND, b"\x01\x02")]
        assert server.controller is not None and server.controller.number == 2

        pump.to_write.put((MessageType.TELEMETRY, bytes.fromhex("0011223344556677")))
        # the listeners see both directions; the controller sees the amplifier's frame
        got = _recv_all(listener, 2)
        assert [(m.arbitration_id, bytes(m.data)) for m in got] == [
            (CMD, b"\x01\x02"), (TEL, bytes.fromhex("0011223344556677"))]
        assert all(abs(m.timestamp - time.time()) < 5.0 for m in got)  # epoch stamps
        assert got[0].timestamp <= got[1].timestamp
        back = _recv_all(host, 1)
        assert [(m.arbitration_id, bytes(m.data)) for m in back] == [
            (TEL, bytes.fromhex("0011223344556677"))]
        mon_text = b""
        while mon_text.count(b">") < 2:
            mon_text += mon.recv(256)
        frames = [ln.split(b" ") for ln in mon_text.split(b">")[:-1]]
        assert [(f[2], f[4]) for f in frames] == [(b"%03X" % CMD, b"0102"),
                                                  (b"%03X" % TEL, b"0011223344556677")]

        # a listener's frame is dropped: not on the bus, so nobody receives it
        listener.send(can.Message(arbitration_id=CMD, data=b"\xee", is_extended_id=False))
        mon.sendall(b"< send %03X 1 EE >" % CMD)
        pump.until(lambda: server.listen_only_drops == 2, "listeners' frames dropped")
        assert pump.frames == [(MessageType.COMMAND, b"\x01\x02")]
        assert host.recv(0.2) is None

        # the controller leaves: the next client to send controls
        host.shutdown()
        pump.until(lambda: server.controller is None, "controller gone")
        listener.send(can.Message(arbitration_id=CMD, data=b"\x03", is_extended_id=False))
        pump.until(lambda: len(pump.frames) == 2, "the new controller's frame")
        assert pump.frames[-1] == (MessageType.COMMAND, b"\x03")
        listener.shutdown()
        mon.close()
    finally:
        pump.stop()
        server.close()


def test_a_listener_that_stops_reading_is_dropped_not_waited_for():
    server = SocketcandServer(node_id=1, port=0, channel="can0")
    frames: list = []
    try:
        ctl = _bcm_client(server, frames)   # BCM, nothing subscribed: reads nothing
        stalled = socket.socket()
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stalled.connect((server.host, server.port))
        stalled.sendall(b"< open can0 >< rawmode >")
        deadline = time.monotonic() + 5
        while len(server.sessions) < 2 or server.sessions[1].mode != "raw":
            server.read_frames()
            assert time.monotonic() < deadline
        time.sleep(0.01)   # past rawmode's quiet moment
        n = 0
        while len(server.sessions) == 2 and n < 200_000:
            server.write_frame(MessageType.TELEMETRY, bytes(8))
            n += 1
        # ~50 bytes a frame: the 1 MiB backlog plus what the kernel buffers took
        assert len(server.sessions) == 1 and server.sessions[0].sock is not stalled
        assert 20_000 < n < 200_000, n
        ctl.close()
        stalled.close()
    finally:
        server.close()


def test_frames_held_after_rawmode_ok_go_out_when_the_quiet_moment_ends():
    """python-can's client reads '< ok >' alone: a frame in the 5 ms after it waits, and
    is sent once that moment ends even if nothing else is sent and the client is silent."""
    server = SocketcandServer(node_id=1, port=0, channel="can0")
    frames: list = []
    try:
        with _bcm_client(server, frames) as s:
            s.sendall(b"< rawmode >")
            deadline = time.monotonic() + 3
            while server.mode != "raw":
                server.read_frames()
                assert time.monotonic() < deadline
            server.write_frame(MessageType.TELEMETRY, bytes(8))   # inside the quiet moment
            assert server.held_back == 1
            got = _poll(server, s, frames, lambda g: g.count(b">") == 2, "held frame")
            assert got.startswith(b"< ok >< frame %03X " % TEL)
            assert got.endswith(b" 0000000000000000 >")
    finally:
        server.close()


def test_frames_a_controller_sent_before_closing_reach_the_bus_though_a_write_to_it_failed():
    """A program leaving sends DISABLE and closes with frames unread (python-can's
    shutdown): the kernel answers with a reset, and the server's next write to that client
    fails. What the client sent before closing still reaches the amplifier and the
    monitor (it was lost when a failed write dropped the session unread: 1 replay in 4)."""
    server = SocketcandServer(node_id=1, port=0, channel="can0")
    frames: list = []
    try:
        mon = _bcm_client(server, frames)
        assert _exchange(server, mon, b"< rawmode >", b"< ok >", frames) == b"< ok >"
        host = _bcm_client(server, frames)
        assert _exchange(server, host, b"< rawmode >", b"< ok >", frames) == b"< ok >"
        _exchange(server, host, b"< send %03X 1 01 >" % CMD, b"", frames)
        assert frames == [(MessageType.COMMAND, b"\x01")] and server.controller.number == 2
        assert b"%03X" % CMD in _collect(server, mon, 3.0, frames, until=b">")
        server.write_frame(MessageType.TELEMETRY, bytes(8))  # the host never reads it
        sess = server.sessions[1]
        # the closing DISABLE, then close with the telemetry unread: a reset (RST)
        host.sendall(b"< send %03X 1 00 >" % STATE)
        host.close()
        deadline = time.monotonic() + 5
        while sess.sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) != errno.ECONNRESET:
            assert time.monotonic() < deadline, "no reset reached the server"
            time.sleep(0.001)
        # the amplifier answers before the server has read the DISABLE: that write fails
        server.write_frame(MessageType.HEARTBEAT, bytes(8))
        got = _collect(server, mon, 3.0, frames, until=b"00 >")
        assert frames[1:] == [(MessageType.STATE_CONTROL, b"\x00")]
        assert (b"< frame %03X " % STATE) in got and got.endswith(b" 00 >"), got
        assert len(server.sessions) == 1 and server.controller is None
        mon.close()
    finally:
        server.close()
