"""A simulated socketcand daemon on 127.0.0.1: the amplifier as one node on the bus it serves.

It speaks socketcand's protocol document (linux-can/socketcand, doc/protocol.md) and
answers where the document is silent as the daemon's sources do (state_nobus.c,
state_bcm.c, state_raw.c)::

    server: < hi >
    client: < open can0 >     server: < ok >       (BCM mode)
                              or < error could not open bus > and the connection closes
    client: < rawmode >       server: < ok >       (< bcmmode > switches back: < ok >)
    client: < send 101 8 0 1 2 3 4 5 6 7 >         (no reply, in either mode)
    raw:  < frame 181 1765000000.000250 0011223344556677 >   (epoch seconds.microseconds)
    BCM:  < frame 181 1765000000.000250 00 11 22 33 44 55 66 77 >  (subscribed ids only)

BCM mode keeps per client the broadcast manager's jobs (:mod:`hil.sim.socketcand_bcm`):
cyclic sends (``add`` / ``update`` / ``delete``) and receive subscriptions
(``subscribe`` / ``filter`` / ``unsubscribe``); only subscribed ids reach a BCM client.
``echo`` answers ``< echo >`` in both modes. A command that is wrong in its mode, or a switch to the
mode already in force, gets ``< error unknown command >``; a malformed one is dropped
without a reply (the daemon only logs it). ``controlmode``, ``isotpmode``,
``muxfilter`` and bit-timing commands are not served (``< error unknown command >``).

Several clients (as the daemon forks one process per client): every client that opened
the bus receives the frames of the bus, the amplifier's and those another client sent
(a CAN_RAW socket sees the other sockets' frames, not its own), so ``candump`` or a
second python-can client can monitor beside ``hil``. One client controls: the first
that sends a frame; its frames reach the amplifier until it disconnects. The others
listen only: their frames are dropped without a reply (counted in ``listen_only_drops``),
as a controller in listen-only mode sends nothing; that keeps a monitor from driving
the amplifier behind the host's back.

Each reply goes out as one TCP segment: python-can's client reads the handshake replies
with single ``recv`` calls and compares them literally.
"""

from __future__ import annotations

import contextlib
import socket
import time
from dataclasses import dataclass, field

from firmware_protocol.enums import MessageType
from hil.sim.ports import CanIdMap, DevicePort, Frame
from hil.sim.socketcand_bcm import NEVER, BcmJobs, Ident, ident_text, parse_frame

RAWMODE_QUIET_S = 0.005
ACCEPT_EVERY_S = 0.002
# a listening client that stops reading is dropped once this much output waits for it
LISTENER_BACKLOG_BYTES = 1 << 20
# socketcand's error class for a damaged frame: CAN_ERR_PROT (linux/can/error.h)
CAN_ERR_PROT = 0x008
UNKNOWN = "< error unknown command >"


@dataclass
class _Session:
    sock: socket.socket
    number: int
    mode: str = "hi"  # hi (awaiting open) -> bcm <-> raw
    buf: str = ""
    out: bytearray = field(default_factory=bytearray)
    quiet_until: float = 0.0
    held: list[str] = field(default_factory=list)
    jobs: BcmJobs = field(default_factory=BcmJobs)
    leaving: bool = False  # its peer is gone: what it sent is read, nothing more goes out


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
        self.listener.listen(8)
        self.listener.setblocking(False)
        self.host, self.port = self.listener.getsockname()[:2]
        self.description = f"socketcand on {self.host}:{self.port} channel {channel}"
        self.sessions: list[_Session] = []
        self.controller: _Session | None = None
        self.connections = 0      # clients accepted so far
        self.refused = 0          # commands dropped as malformed or unknown
        self.listen_only_drops = 0
        self.held_back = 0        # frames held in the moment after rawmode's ok
        self._out_frames: list[Frame] = []
        self._next_accept_s = 0.0
        self._jobs = False  # some client has BCM jobs (else the timers are not looked at)

    # compatibility with single-client callers: the controlling (else the newest) client
    @property
    def client(self) -> socket.socket | None:
        s = self.controller or (self.sessions[-1] if self.sessions else None)
        return s.sock if s is not None else None

    @property
    def mode(self) -> str:
        s = self.controller or (self.sessions[-1] if self.sessions else None)
        return s.mode if s is not None else "closed"

    def fds(self) -> list[int]:
        return [self.listener.fileno(), *(s.sock.fileno() for s in self.sessions)]

    def wait(self, timeout_s: float) -> None:
        # a cyclic BCM job or a throttled frame may be due before the amplifier's deadline
        if not self._jobs:
            super().wait(timeout_s)
            return
        now = time.perf_counter()
        due = min((sess.jobs.next_due() for sess in self.sessions), default=NEVER)
        super().wait(min(timeout_s, max(due - now, 0.0)))

    # -- connections -----------------------------------------------------------------

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.setblocking(False)
            self.connections += 1
            s = _Session(conn, self.connections)
            self.sessions.append(s)
            self._send(s, "< hi >")

    def _drop(self, s: _Session) -> None:
        with contextlib.suppress(OSError):
            s.sock.close()
        if s in self.sessions:
            self.sessions.remove(s)
        if self.controller is s:
            self.controller = None  # the next client to send a frame controls
        s.mode = "closed"

    def _lost(self, s: _Session) -> None:
        """A write to ``s`` failed: its peer has closed (python-can's ``shutdown`` with
        replies unread resets the connection). The frames it sent before closing may still
        wait unread in our socket (a DISABLE as a program leaves): they reach the bus
        first, then the session goes. Dropping at once lost 1 to 3 closing DISABLEs."""
        if s.leaving or s not in self.sessions:
            return
        s.leaving = True
        with contextlib.suppress(OSError):  # EAGAIN once drained; ECONNRESET after the data
            while data := s.sock.recv(65536):
                s.buf += data.decode("ascii", errors="replace")
        self._parse(s)
        self._drop(s)

    def _send(self, s: _Session, text: str) -> None:
        """One reply or frame to one client. The controlling client is written to at once
        (the amplifier's host); a listener's output queues when its socket is full and the
        listener is dropped past LISTENER_BACKLOG_BYTES, so a stalled monitor never stalls
        the amplifier."""
        data = text.encode("ascii")
        if s.leaving:
            return
        if s.out:
            self._flush(s)
            if s.leaving:
                return
            if s.out:
                s.out += data
                if len(s.out) > LISTENER_BACKLOG_BYTES:
                    self._drop(s)
                return
        try:
            n = s.sock.send(data)
        except BlockingIOError:
            n = 0
        except OSError:
            self._lost(s)
            return
        if n == len(data):
            return
        if s is self.controller or s.mode == "hi":
            try:
                s.sock.setblocking(True)
                s.sock.sendall(data[n:])
                s.sock.setblocking(False)
            except OSError:
                self._lost(s)
            return
        s.out += data[n:]

    def _flush(self, s: _Session) -> None:
        try:
            n = s.sock.send(s.out)
        except BlockingIOError:
            return
        except OSError:
            self._lost(s)
            return
        del s.out[:n]

    # -- input -----------------------------------------------------------------------

    def read_frames(self, max_frames: int = 0) -> list[Frame]:
        now = time.perf_counter()
        if now >= self._next_accept_s or not self.sessions:
            # a new client waits at most ACCEPT_EVERY_S; the hot path (thousands of calls a
            # second) does not pay a failed accept() each time
            self._next_accept_s = now + ACCEPT_EVERY_S
            self._accept()
        for s in list(self.sessions):
            if s.out:
                self._flush(s)
            if s.quiet_until and now >= s.quiet_until:
                self._end_quiet(s)  # held frames go out when the quiet moment ends
            try:
                data = s.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                self._drop(s)
                continue
            if not data:
                self._drop(s)
                continue
            s.buf += data.decode("ascii", errors="replace")
            if s.quiet_until and s.mode == "raw":
                self._end_quiet(s)  # the client has read rawmode's ok: it speaks again
            self._parse(s)
        self._run_timers()
        out, self._out_frames = self._out_frames, []
        return out

    def _parse(self, s: _Session) -> None:
        buf = s.buf
        while s in self.sessions:
            start = buf.find("<")
            if start < 0:
                buf = ""
                break
            end = buf.find(">", start)
            if end < 0:
                buf = buf[start:] if len(buf) - start < 512 else ""
                break
            self._command(s, buf[start + 1 : end].split())
            buf = buf[end + 1 :]
        s.buf = buf

    def _command(self, s: _Session, words: list[str]) -> None:
        if not words:
            return
        verb, args = words[0], words[1:]
        if s.mode == "hi":
            if verb == "open" and len(args) == 1:
                if args[0] == self.channel:
                    s.mode = "bcm"
                    self._send(s, "< ok >")
                else:
                    # the document: "an error is returned and the connection is terminated"
                    self._send(s, "< error could not open bus >")
                    self._drop(s)
            else:
                self.refused += 1
                self._send(s, UNKNOWN)
            return
        if verb in ("rawmode", "bcmmode") and not args:
            target = "raw" if verb == "rawmode" else "bcm"
            if s.mode == target:  # the daemon: no state change, so an unknown command
                self.refused += 1
                self._send(s, UNKNOWN)
                return
            s.mode = target
            s.jobs.clear()  # the daemon closes the BCM socket: its jobs go with it
            self._send(s, "< ok >")
            if target == "raw":
                # python-can's client compares its next recv with '< ok >' literally: a
                # frame sent right behind it would land in the same read. Frames wait
                # until the client speaks again, or 5 ms
                s.held = []
                s.quiet_until = time.perf_counter() + RAWMODE_QUIET_S
            return
        if verb == "echo" and not args:
            self._send(s, "< echo >")
            return
        if verb == "send":
            parsed = parse_frame(args)
            if parsed is None:
                self.refused += 1
                return
            self._from_client(s, *parsed)
            return
        if s.mode == "bcm":
            done = s.jobs.command(verb, args, time.perf_counter())
            if done is not None:
                self.refused += not done
                self._jobs = self._jobs or bool(s.jobs)
                return
        self.refused += 1
        self._send(s, UNKNOWN)

    def _run_timers(self) -> None:
        if not self._jobs:
            return  # the hot path (raw mode, no BCM jobs): nothing to look at
        self._jobs = any(s.jobs for s in self.sessions)
        now = time.perf_counter()
        for s in list(self.sessions):
            for job in s.jobs.due_tx(now):
                self._from_client(s, job.ident, job.data)
            for ident, ts, data in s.jobs.released(now):
                self._send_bcm(s, ident, data, ts)

    def _from_client(self, s: _Session, ident: Ident, data: bytes) -> None:
        """A frame a client put on the bus: to the amplifier and to the other clients if
        ``s`` controls (the first client to send does), dropped if it listens only."""
        if self.controller is None:
            self.controller = s
        if s is not self.controller:
            self.listen_only_drops += 1
            return
        t = self.ids.lookup(ident[0], data, extended=ident[1])
        if t is not None:
            self._out_frames.append((t, data))
        if len(self.sessions) > 1:
            self._broadcast(ident, data, skip=s)

    # -- output ----------------------------------------------------------------------

    def _broadcast(self, ident: Ident, data: bytes, skip: _Session | None = None) -> None:
        ts = time.time()  # socketcand stamps frames with the kernel's epoch time
        for s in list(self.sessions):
            if s is not skip:
                self._deliver(s, ident, data, ts)

    def _deliver(self, s: _Session, ident: Ident, data: bytes, ts: float) -> None:
        if s.mode == "raw":
            # the daemon's raw mode writes the bytes unspaced (python-can parses exactly
            # that); the document's example spaces them as in BCM mode
            text = f"< frame {ident_text(ident)} {ts:.6f} {data.hex().upper()} >"
            if s.quiet_until:
                if time.perf_counter() < s.quiet_until:
                    s.held.append(text)  # sent once the client has spoken
                    self.held_back += 1
                    return
                self._end_quiet(s)
            self._send(s, text)
        elif s.mode == "bcm" and s.jobs.rx:
            if s.jobs.received(ident, data, ts, time.perf_counter()) is not None:
                self._send_bcm(s, ident, data, ts)

    def _send_bcm(self, s: _Session, ident: Ident, data: bytes, ts: float) -> None:
        body = "".join(f" {b:02X}" for b in data)
        self._send(s, f"< frame {ident_text(ident)} {ts:.6f}{body} >")

    def _end_quiet(self, s: _Session) -> None:
        s.quiet_until = 0.0
        held, s.held = s.held, []
        for text in held:
            self._send(s, text)

    def write_frame(self, msg_type: MessageType, payload: bytes) -> None:
        arb = self.ids.tx[msg_type]
        self._broadcast((arb, arb > 0x7FF), payload)

    def write_corrupt(self, msg_type: MessageType, payload: bytes) -> None:
        # a frame damaged on the wire reaches socketcand as a CAN error frame (protocol
        # error class), forwarded in raw mode as "< error CLASS TS >"
        ts = time.time()
        for s in list(self.sessions):
            if s.mode == "raw" and not s.quiet_until:
                self._send(s, f"< error {CAN_ERR_PROT:03X} {ts:.6f} >")

    def close(self) -> None:
        for s in list(self.sessions):
            self._drop(s)
        with contextlib.suppress(OSError):
            self.listener.close()
