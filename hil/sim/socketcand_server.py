"""A simulated socketcand daemon on 127.0.0.1, for python-can's ``socketcand`` client.

The exchange python-can's client (can/interfaces/socketcand/socketcand.py) expects,
as the real daemon (linux-can/socketcand) speaks it::

    server: < hi >
    client: < open can0 >        server: < ok >      (or < error unknown bus >)
    client: < rawmode >          server: < ok >
    client: < send 101 8 0 1 2 3 4 5 6 7 >           (hex bytes, no padding)
    server: < frame 181 1765000000.000250 0011223344556677 > (epoch seconds.microseconds)

Each reply is sent as one TCP segment, because the client reads the handshake
replies with single ``recv`` calls and compares them literally. One client at a
time; when it disconnects the server waits for the next one (the amplifier's
watchdog meanwhile takes the torque off).
"""

from __future__ import annotations

import contextlib
import socket
import time

from firmware_protocol.enums import MessageType
from hil.sim.ports import CanIdMap, DevicePort, Frame

RAWMODE_QUIET_S = 0.005


class SocketcandServer(DevicePort):
    """Serve the socketcand protocol on ``host:port`` (port 0 picks a free one)."""

    def __init__(
        self,
        node_id: int = 1,
        host: str = "127.0.0.1",
        port: int = 0,
        channel: str = "can0",
    ) -> None:
        self.channel = channel
        self.ids = CanIdMap(node_id)
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind((host, port))
        self.listener.listen(4)
        self.listener.setblocking(False)
        self.host, self.port = self.listener.getsockname()[:2]
        self.description = f"socketcand on {self.host}:{self.port} channel {channel}"
        self.client: socket.socket | None = None
        self.mode = "closed"  # closed -> hi (awaiting open) -> bcm -> raw
        self._buf = ""
        self._t0 = time.time()
        self.sessions = 0
        self.refused = 0
        self._quiet_until = 0.0
        self._held: list[tuple[MessageType, bytes]] = []
        self.held_back = 0  # frames held in the moment after rawmode's ok

    def fds(self) -> list[int]:
        return [self.client.fileno() if self.client is not None else self.listener.fileno()]

    def _accept(self) -> None:
        try:
            conn, _ = self.listener.accept()
        except BlockingIOError:
            return
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.setblocking(False)
        self.client = conn
        self.mode = "hi"
        self._buf = ""
        self.sessions += 1
        self._send("< hi >")

    def _drop_client(self) -> None:
        if self.client is not None:
            with contextlib.suppress(OSError):
                self.client.close()
        self.client = None
        self.mode = "closed"
        self._buf = ""

    def _send(self, text: str) -> None:
        client = self.client
        if client is None:
            return
        data = text.encode("ascii")
        try:
            n = client.send(data)  # non-blocking: one frame almost always goes in one call
            if n < len(data):
                client.setblocking(True)
                client.sendall(data[n:])
                client.setblocking(False)
        except BlockingIOError:
            client.setblocking(True)
            try:
                client.sendall(data)
            except OSError:
                self._drop_client()
                return
            client.setblocking(False)
        except OSError:
            self._drop_client()

    def read_frames(self, max_frames: int = 0) -> list[Frame]:
        if self.client is None:
            self._accept()
            if self.client is None:
                return []
        try:
            data = self.client.recv(65536)
        except BlockingIOError:
            return []
        except OSError:
            self._drop_client()
            return []
        if not data:
            self._drop_client()
            return []
        self._buf += data.decode("ascii", errors="replace")
        if self._quiet_until and self.mode == "raw":
            self._end_quiet()  # the client has read rawmode's ok: it speaks again
        out: list[Frame] = []
        buf = self._buf
        while True:
            start = buf.find("<")
            if start < 0:
                buf = ""
                break
            end = buf.find(">", start)
            if end < 0:
                buf = buf[start:] if len(buf) - start < 512 else ""
                break
            frame = self._command(buf[start + 1 : end].split())
            if frame is not None:
                out.append(frame)
            buf = buf[end + 1 :]
        self._buf = buf
        return out

    def _command(self, words: list[str]) -> Frame | None:
        if not words:
            return None
        verb = words[0]
        if self.mode == "hi":
            if verb == "open" and len(words) == 2:
                if words[1] == self.channel:
                    self.mode = "bcm"
                    self._send("< ok >")
                else:
                    self._send("< error unknown bus >")
            else:
                self._send("< error expected open >")
            return None
        if verb == "rawmode":
            self.mode = "raw"
            self._send("< ok >")
            # python-can's client compares its next recv with '< ok >' literally: a frame
            # sent right behind it would land in the same read. Frames wait until the client
            # speaks again, or 5 ms
            self._held = []
            self._quiet_until = time.perf_counter() + RAWMODE_QUIET_S
            return None
        if verb == "bcmmode":
            self.mode = "bcm"
            self._send("< ok >")
            return None
        if verb == "echo":
            self._send("< echo >")
            return None
        if verb == "send" and self.mode == "raw" and len(words) >= 3:
            try:
                arb = int(words[1], 16)
                n = int(words[2], 16)
                data = bytes(int(b, 16) for b in words[3 : 3 + n])
            except ValueError:
                self.refused += 1
                return None
            if len(data) != n:
                self.refused += 1
                return None
            # socketcand writes a 29-bit id with 8 hex digits, an 11-bit one with 3
            t = self.ids.lookup(arb, data, extended=len(words[1]) > 3)
            return (t, data) if t is not None else None
        self.refused += 1
        self._send("< error unknown command >")
        return None

    def write_frame(self, msg_type: MessageType, payload: bytes) -> None:
        if self.mode != "raw":
            return
        if self._quiet_until:
            if time.perf_counter() < self._quiet_until:
                self._held.append((msg_type, payload))  # sent once the client has spoken
                self.held_back += 1
                return
            self._end_quiet()
        arb = self.ids.tx[msg_type]
        ts = time.time()  # socketcand stamps frames with the kernel's epoch time
        ident = f"{arb:08X}" if arb > 0x7FF else f"{arb:03X}"
        self._send(f"< frame {ident} {ts:.6f} {payload.hex().upper()} >")

    def _end_quiet(self) -> None:
        self._quiet_until = 0.0
        held, self._held = self._held, []
        for t, p in held:
            self.write_frame(t, p)

    def write_corrupt(self, msg_type: MessageType, payload: bytes) -> None:
        # socketcand forwards a CAN error frame as "< error ID TS >"
        if self.mode == "raw":
            self._send(f"< error 20000000 {time.time():.6f} >")

    def close(self) -> None:
        self._drop_client()
        with contextlib.suppress(OSError):
            self.listener.close()
